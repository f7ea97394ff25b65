"""Benchmarks: `costaware bench perf` (throughput and timings)."""
