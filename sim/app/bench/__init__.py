"""Benchmarks and experiments: `costaware bench perf`, `bench paper` (the sweep) and `bench report`."""
