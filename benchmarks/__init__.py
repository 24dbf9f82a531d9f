"""Benchmarks: `make bench` (python -m benchmarks) runs every benchmarks/bench_*.py.

Each module defines `run() -> dict[str, object]` returning its figures (numbers with units in
their keys). The runner writes all of them to benchmarks/results/latest.json and a readable
benchmarks/results/latest.md. Benchmarks measure; tests never assert on timings.
"""
