"""Harmonic against time-domain state on a generated cohort.

Run alone with `python -m benchmarks bench_state_cohort` (about 2 min on 2 cores). The same
cohort run twice, once per state kind, and nothing else different:
`python -m app cohort --patients 16 --seed 1 --arms random --initial-impedance random
--workers 2 --features time|harmonic` (16 validated generated patients, one random feasible
initial impedance per patient, random initial policy, 135 updates at most). Figures, per
state kind (prefix time_ or harmonic_):

- success_rate, median_updates, mean_updates (failures count as 135), safety_resets_mean:
  each state by its own success rule (time: every peak in its target set; harmonic: the
  cycle's RMS z-score against the normative mean <= 1; 8 of the last 10 updates);
- final_rms_deg_median, final_rms_z_median, final_out_of_band_frac_median: the normative-band
  error of the final knee profile (research.cohort.final_profile_error), whatever the state;
- final_in_band: trials whose final profile has RMS z <= 1 (the harmonic rule's edge);
  final_peaks_in_target: trials whose final peaks are all in the time state's target set
  (|peak error| <= 1.5 deg, |timing error| <= 3 %): each state measured by the other's rule;
- success_rms_deg_median: median final RMS (deg) of the successful trials.
- with a labels file (`--labels FILE`): {time|harmonic}_random_{reachable|unreachable}_*
  (benchmarks.bench_cohort.reach_figures).

The 48-patient cohort protocol of docs/research/tuning.md (seed 0, arms random and loo) takes
about 10 minutes per state kind and is run by hand (docs/research/harmonic.md gives the command).
"""

from __future__ import annotations

import os
import statistics
import tempfile
from pathlib import Path
from typing import Any

PATIENTS = 16
SEED = 1
WORKERS = 2
PEAK_TARGET_DEG = 1.5
TIMING_TARGET_PCT = 3.0


def _peaks_in_target(t: dict[str, Any]) -> bool:
    return all(
        abs(p) <= PEAK_TARGET_DEG and abs(d) <= TIMING_TARGET_PCT
        for p, d in t["final_error"].values()
    )


def cross_check(trials: list[dict[str, Any]]) -> dict[str, Any]:
    """Final-state counts by each rule and the successful trials' median final RMS (deg)."""
    fp = [t for t in trials if t.get("final_profile")]
    ok = [t["final_profile"]["rms_deg"] for t in fp if t["success"]]
    return {
        "final_in_band": sum(t["final_profile"]["rms_z"] <= 1.0 for t in fp),
        "final_peaks_in_target": sum(_peaks_in_target(t) for t in trials),
        "success_rms_deg_median": round(statistics.median(ok), 2) if ok else None,
    }


def run() -> dict[str, object]:
    from benchmarks.__main__ import LABELS_ENV
    from benchmarks.bench_cohort import reach_figures
    from benchmarks.research.cohort import CohortConfig, run_cohort

    out: dict[str, object] = {"patients": PATIENTS, "seed": SEED}
    with tempfile.TemporaryDirectory() as tmp:
        for features in ("time", "harmonic"):
            cfg = CohortConfig(patients=PATIENTS, seed=SEED, arms=("random",),
                               initial_impedance="random", workers=WORKERS,
                               features=features, progress=False,
                               labels=os.environ.get(LABELS_ENV))  # fmt: skip
            rep = run_cohort(cfg, Path(tmp) / f"{features}.json")
            s = rep["summary"]["random"]
            keys = ("success_rate", "median_updates", "mean_updates", "safety_resets_mean",
                    "final_rms_deg_median", "final_rms_z_median",
                    "final_out_of_band_frac_median")  # fmt: skip
            for k in keys:
                out[f"{features}_{k}"] = s[k]
            for k, v in cross_check(rep["trials"]).items():
                out[f"{features}_{k}"] = v
            out[f"{features}_n"] = s["n"]
            out.update(reach_figures(rep, f"{features}_"))
            out[f"{features}_wall_s"] = rep["wall_s"]
    return out


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
