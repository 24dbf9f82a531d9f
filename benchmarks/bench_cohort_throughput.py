"""Cohort runner throughput: local process pool against one process.

`python -m benchmarks bench_cohort_throughput` (about 2.5 min on 2 cores). Figures:

- throughput_*: trials per minute of the same 16 random-arm trials (population seed 3,
  START_PARAMS; validation walks included) with 1 and with 2 local worker processes, the
  speedup, and whether both gave identical results.

The two vCPUs of the benchmark machine are shared and their speed drifts: the same code gave
1.67x, 1.97x and 1.89x in three runs of this section on one day. A measured "ceiling" (two CPU
loops against one) scattered from 1.21x to 2.15x and was dropped as a figure.
"""

from __future__ import annotations

import time
from typing import Any

WORKERS = 2
THROUGHPUT_TRIALS = 16


def _throughput() -> dict[str, Any]:
    from benchmarks.research.cohort import CohortConfig, CohortRun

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
    return out


def run() -> dict[str, object]:
    return _throughput()


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
