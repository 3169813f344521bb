"""Benchmarks on systems mneme was not written for."""
