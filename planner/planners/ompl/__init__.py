"""OMPL's planners as costaware peers: ``peer`` (the registered planners, parent side), ``worker`` (the
child process that runs OMPL) and ``convert`` (what both sides share)."""
