"""Cohort runner throughput (issue 10): local process pool against one process.

`python -m benchmarks bench_cohort_throughput` (about 5 min on 2 cores). Figures:

- throughput_*: trials per minute of the same 16 random-arm trials (population seed 3,
  START_PARAMS; validation walks included) with 1 and with 2 local worker processes, the
  speedup, and whether both gave identical results.
- cpu_parallel_ceiling: what the machine's cores allow a process pool at all: the
  throughput of two identical pure-Python CPU loops in two processes against one loop in one
  (2.0 on two full cores, less on shared or hyper-threaded ones; median of 5).
- throughput_efficiency: the measured speedup as a fraction of that ceiling.
"""

from __future__ import annotations

import time
from typing import Any

WORKERS = 2
THROUGHPUT_TRIALS = 16
CEILING_LOOP = 15_000_000
"""Iterations of the pure-Python loop of _cpu_loop_s (about 0.5 s on one core)."""


def _cpu_loop_s(n: int) -> float:
    """Wall time (s) of a pure-Python integer loop of n iterations in this process."""
    t0 = time.perf_counter()
    acc = 0
    for i in range(n):
        acc += i
    assert acc >= 0
    return time.perf_counter() - t0


def _parallel_ceiling(workers: int = WORKERS, repeats: int = 5) -> float:
    """Throughput of `workers` identical CPU loops in `workers` processes against one loop
    in one process: what the machine's cores allow a process pool. The median over
    `repeats` interleaved pairs (one loop alone, then `workers` at once), since the clock
    rate of shared cores drifts between measurements."""
    import multiprocessing as mp

    ratios = []
    with mp.get_context("spawn").Pool(workers) as pool:
        pool.map(_cpu_loop_s, [1000] * workers)  # start the processes first
        for _ in range(repeats):
            one = pool.apply(_cpu_loop_s, (CEILING_LOOP,))
            t0 = time.perf_counter()
            pool.map(_cpu_loop_s, [CEILING_LOOP] * workers, chunksize=1)
            ratios.append(workers * one / (time.perf_counter() - t0))
    return round(float(sorted(ratios)[len(ratios) // 2]), 2)


def _throughput() -> dict[str, Any]:
    from app.cohort import CohortConfig, CohortRun

    out: dict[str, Any] = {}
    results = {}
    for w in (1, WORKERS):
        cfg = CohortConfig(patients=THROUGHPUT_TRIALS, seed=3, arms=("random",),
                           initial_impedance="start", workers=w, progress=False)  # fmt: skip
        run = CohortRun(cfg)
        t0 = time.perf_counter()
        with run.executor:
            patients, _ = run._cohort()
            trials = run._run([run._trial(p, "random", "table2", None) for p in patients], "t")
        wall = time.perf_counter() - t0
        out[f"throughput_trials_per_min_workers{w}"] = round(60 * len(trials) / wall, 2)
        results[w] = trials
    out["throughput_speedup"] = round(
        out[f"throughput_trials_per_min_workers{WORKERS}"]
        / out["throughput_trials_per_min_workers1"],
        2,
    )
    out["throughput_identical_results"] = results[1] == results[WORKERS]
    out["cpu_parallel_ceiling"] = _parallel_ceiling()
    out["throughput_efficiency"] = round(out["throughput_speedup"] / out["cpu_parallel_ceiling"], 2)
    return out


def run() -> dict[str, object]:
    return _throughput()


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
