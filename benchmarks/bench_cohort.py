"""Cohort benchmark: the paper's protocols on a validated virtual cohort.

Run alone with `python -m benchmarks bench_cohort` (about 15 min on 2 cores; it is a bench,
not a test). Figures:

- table2_*: 48 generated patients (population seed 0), one block each with a random
  feasible initial impedance; arms random (random initial policy) and loo (pre-trained
  leave-one-out on the other patients' random-arm samples); success within 135 updates,
  median and mean updates (failures count as 135), phases needing online policy updates.
- fig4b_*: offline-only policies from 15-135 samples on the first 6 patients.
- fig8_*: the level-trained leave-one-out policy on 5 deg ramps for the first 6 patients.
- throughput: its own section, benchmarks/bench_cohort_throughput.py.

The report of the main run is written to benchmarks/results/cohort.{json,md,png}
(`python -m app cohort --patients 48 --seed 0 --arms random,loo --initial-impedance random
--workers 2 --fig4b 6 --fig8 6 --json benchmarks/results/cohort.json`).
"""

from __future__ import annotations

from pathlib import Path

RESULTS = Path(__file__).parent / "results"
PATIENTS = 48
WORKERS = 2


def run() -> dict[str, object]:
    from app.cohort import CohortConfig, run_cohort

    RESULTS.mkdir(exist_ok=True)
    cfg = CohortConfig(patients=PATIENTS, seed=0, arms=("random", "loo"),
                       initial_impedance="random", workers=WORKERS, fig4b=6, fig8=6,
                       progress=False)  # fmt: skip
    path = RESULTS / "cohort.json"
    # Resumes from benchmarks/results/cohort.json.partial.jsonl when present (delete it for
    # a fresh run; table2_wall_s is then the wall time of the run that completed it).
    rep = run_cohort(cfg, path)
    out: dict[str, object] = {"cohort_patients": len(rep["cohort"]["patients"]),
                              "cohort_rejected_draws": len(rep["cohort"]["rejected"])}  # fmt: skip
    for arm, s in rep["summary"].items():
        for k, v in s.items():
            out[f"table2_{arm}_{k}"] = v
    for r in rep["fig4b"]:
        out[f"fig4b_N{r['samples']}_mean_phases_successful"] = r["mean_phases_successful"]
        out[f"fig4b_N{r['samples']}_session_success_rate"] = r["session_success_rate"]
    for r in rep["fig8"]:
        out[f"fig8_{r['mode']}_success_rate"] = r["success_rate"]
        out[f"fig8_{r['mode']}_success_without_policy_updates"] = r[
            "success_without_policy_updates"
        ]
        out[f"fig8_{r['mode']}_n"] = r["n"]
    out["table2_wall_s"] = rep["wall_s"]
    out["report"] = str(path.with_suffix(".md"))
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
