"""Rerun recordings: writing one ``.rrd`` per run (record.py) and reading recordings back (logs.py, plot.py); the
format is documented in docs/recording.md. The only package that imports ``rerun``; it imports
:mod:`sim.execution` (robot geometry) and :mod:`planner`, never :mod:`sim.app`."""
