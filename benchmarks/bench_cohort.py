"""Cohort benchmark: the paper's protocols on a validated virtual cohort.

Run alone with `python -m benchmarks bench_cohort` (about 30 min on 2 cores with the
harmonic run; it is a bench, not a test). Figures:

- table2_*: 48 generated patients (population seed 0), one block each with a random
  feasible initial impedance; arms random (random initial policy) and loo (pre-trained
  leave-one-out on the other patients' random-arm samples); success within 135 updates,
  median and mean updates (failures count as 135), phases needing online policy updates.
- fig4b_*: offline-only policies from 15-135 samples on the first 6 patients.
- fig8_*: the level-trained leave-one-out policy on 5 deg ramps for the first 6 patients.
- harmonic_table2_*: the same Table II protocol (the same 48 patients, impedances, seeds and
  arms) with the harmonic state (`--features harmonic`), its own success rule
  (docs/research/harmonic.md); report benchmarks/results/cohort_harmonic.{json,md,png}.
- With a labels file (`python -m benchmarks bench_cohort --labels FILE`, see
  benchmarks.reach_labels): [harmonic_]table2_{arm}_{reachable|unreachable}_{success_rate,
  median_updates, mean_updates, n} over the patients the file labels reachable or unreachable,
  reach_labels (the file) and reach_unlabelled (cohort patients it does not label).
- throughput: its own section, benchmarks/bench_cohort_throughput.py.

The report of the main run is written to benchmarks/results/cohort.{json,md,png}
(`python -m app cohort --patients 48 --seed 0 --arms random,loo --initial-impedance random
--workers 2 --fig4b 6 --fig8 6 --json benchmarks/results/cohort.json`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from benchmarks.__main__ import LABELS_ENV

RESULTS = Path(__file__).parent / "results"
PATIENTS = 48
WORKERS = 2
REACH_KEYS = ("success_rate", "median_updates", "mean_updates", "n")


def reach_figures(rep: dict[str, Any], prefix: str) -> dict[str, object]:
    """The reachable / unreachable split of a cohort report run with labels ({} without)."""
    by = rep.get("by_reach")
    if not by:
        return {}
    out: dict[str, object] = {}
    for arm, groups in by["summary"].items():
        for group, s in groups.items():
            for k in REACH_KEYS:
                out[f"{prefix}{arm}_{group}_{k}"] = s[k]
    out["reach_labels"] = rep["config"]["labels"]
    out["reach_unlabelled"] = len(by["unlabelled"])
    return out


def run() -> dict[str, object]:
    from benchmarks.research.cohort import CohortConfig, run_cohort

    RESULTS.mkdir(exist_ok=True)
    labels = os.environ.get(LABELS_ENV)
    out: dict[str, object] = {}
    for features, prefix in (("time", ""), ("harmonic", "harmonic_")):
        paper = features == "time"  # Fig. 4b and Fig. 8 are the time state's protocols
        cfg = CohortConfig(patients=PATIENTS, seed=0, arms=("random", "loo"),
                           initial_impedance="random", workers=WORKERS, features=features,
                           fig4b=6 if paper else 0, fig8=6 if paper else 0, progress=False,
                           labels=labels)  # fmt: skip
        path = RESULTS / ("cohort.json" if paper else "cohort_harmonic.json")
        # Resumes from benchmarks/results/cohort.json.partial.jsonl when present (delete it
        # for a fresh run; table2_wall_s is then the wall time of the run that completed it).
        rep = run_cohort(cfg, path)
        if paper:
            out["cohort_patients"] = len(rep["cohort"]["patients"])
            out["cohort_rejected_draws"] = len(rep["cohort"]["rejected"])
        for arm, s in rep["summary"].items():
            for k, v in s.items():
                out[f"{prefix}table2_{arm}_{k}"] = v
        out.update(reach_figures(rep, f"{prefix}table2_"))
        for r in rep["fig4b"]:
            out[f"fig4b_N{r['samples']}_mean_phases_successful"] = r["mean_phases_successful"]
            out[f"fig4b_N{r['samples']}_session_success_rate"] = r["session_success_rate"]
        for r in rep["fig8"]:
            out[f"fig8_{r['mode']}_success_rate"] = r["success_rate"]
            out[f"fig8_{r['mode']}_success_without_policy_updates"] = r[
                "success_without_policy_updates"
            ]
            out[f"fig8_{r['mode']}_n"] = r["n"]
        out[f"{prefix}table2_wall_s"] = rep["wall_s"]
        out[f"{prefix}report"] = str(path.with_suffix(".md"))
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
