"""The application: the ``costaware`` command line and the experiments (benchmarks, the paper's sweep and its
report). It may import every other package; none imports it."""
