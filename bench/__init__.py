"""Benchmarks: speed and memory scripts that print a table and write ``bench/results/``; run as ``python -m bench.NAME``."""
