"""How close to the normative mean a patient's knee can be tuned at all (docs/harmonic.md).

`python -m benchmarks.harmonic_reachable gen1_0 gen1_2 ...` prints, per patient (any
sim.patients.get_patient name), the whole-cycle RMS z-score of the mean knee profile
(tuner.harmonic.profile_band_error) at START_PARAMS and the lowest one a bounded Powell search
over the 12 impedance parameters found (at most MAX_EVALS evaluations; each applies the
parameters and walks 1 + CYCLES cycles on one continuous sim plant, the first discarded).
It is a local search on noisy evaluations: its best is an upper bound on what is reachable
from the start set, and slightly optimistic as a noisy minimum. About 25 s per patient.
"""

from __future__ import annotations

import json
import sys

import numpy as np

MAX_EVALS = 500
CYCLES = 4
PLANT_SEED = 5


def reachable(patient: str, max_evals: int = MAX_EVALS) -> dict[str, float | int]:
    """{"start_rms_z", "best_rms_z", "evaluations"} for one patient (RMS z, 1 = band edge)."""
    from scipy.optimize import minimize

    from plant.types import ImpedanceParams, PlantFaultError
    from sim.params import DEFAULT_BOUNDS, START_PARAMS
    from sim.plant import SimPlant
    from tuner.harmonic import mean_profile, profile_band_error
    from tuner.normative import load_curve

    curve = load_curve("adult_natural")
    lo, hi = (a.ravel() for a in DEFAULT_BOUNDS.arrays())
    plant = SimPlant(patient, seed=PLANT_SEED)
    n = 0

    def rms_z(v: np.ndarray) -> float:  # v: the 12 parameters as fractions of their ranges
        nonlocal n
        n += 1
        p = np.clip(lo + v * (hi - lo), lo, hi).reshape(4, 3).round(4)
        plant.apply(ImpedanceParams.from_array(p))
        try:
            cs = plant.walk(1 + CYCLES)[1:]
        except PlantFaultError:  # fell: far outside the band
            return 10.0
        cs = [c for c in cs if c.ok] or cs
        prof = mean_profile([(c.knee_angle_deg, c.t_s, c.duration_s) for c in cs])
        return profile_band_error(prof, curve)["rms_z"]

    v0 = (START_PARAMS.to_array().ravel() - lo) / (hi - lo)
    start = rms_z(v0)
    res = minimize(rms_z, v0, method="Powell", bounds=[(0.0, 1.0)] * 12,
                   options={"maxfev": max_evals, "xtol": 1e-2, "ftol": 1e-3})  # fmt: skip
    return {"start_rms_z": round(start, 3), "best_rms_z": round(float(res.fun), 3),
            "evaluations": n}  # fmt: skip


if __name__ == "__main__":
    for name in sys.argv[1:]:
        print(json.dumps({"patient": name, **reachable(name)}), flush=True)
