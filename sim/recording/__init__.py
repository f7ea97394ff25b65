"""Rerun recordings: writing one ``.rrd`` per run and reading recordings back. The only package that imports
``rerun``; it imports :mod:`sim.execution` (robot geometry) and :mod:`planner`, never :mod:`sim.app`."""
