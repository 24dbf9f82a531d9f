"""How close to its target a patient's knee can be tuned at all (docs/harmonic.md,
docs/tuning.md).

`python -m benchmarks.harmonic_reachable gen1_0 gen1_2 ...` prints, per patient (any
sim.patients.get_patient name), the whole-cycle RMS z-score of the mean knee profile
(tuner.harmonic.profile_band_error) at START_PARAMS and the lowest one a bounded Powell search
over the 12 impedance parameters found (at most MAX_EVALS evaluations; each applies the
parameters and walks 1 + CYCLES cycles on one continuous sim plant, the first discarded).
`--target time` does the same for the time-domain target set of the sessions (the peak and
stance/swing-normalised timing errors of app.session.observe): the score is the summed squared
excess of each phase's errors over 2/3 of the target set (1.0 deg, 2 %), in target-set units,
and the report gives the errors at the best set and whether every phase is in the target set
(|peak| <= 1.5 deg, |timing| <= 3 %) there.
It is a local search on noisy evaluations: its best is an upper bound on what is reachable
from the start set, and slightly optimistic as a noisy minimum. About 25 s per patient.

`python -m benchmarks.harmonic_reachable --predictors FILE` reads such a JSON-lines file
(`--target time` rows) and prints, for each numeric field of the patients' draws, a
one-variable logistic fit of "in the target set at the best set" on the standardised field:
its coefficient (per SD of the field; negative: larger values are reachable less often), the
likelihood-ratio statistic and its chi-square p-value (1 degree of freedom), strongest first.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from sim.patients import POPULATION, Patient, get_patient

MAX_EVALS = 500
CYCLES = 4
PLANT_SEED = 5
TIME_MARGIN = (1.0, 0.02)
"""Errors (deg, cycle fraction) below which the time score is 0: inside the target set with
a margin for the stride-to-stride noise of a 4-cycle update."""


def _search(
    patient: str, score: Callable[[Sequence[Any]], float], max_evals: int
) -> tuple[float, float, np.ndarray, int]:
    """Powell over the 12 parameters (as fractions of their ranges) of score(cycles), from
    START_PARAMS. Returns (score at START, best score, best parameters (4, 3), evaluations)."""
    from scipy.optimize import minimize

    from plant.types import ImpedanceParams, PlantFaultError
    from sim.params import DEFAULT_BOUNDS, START_PARAMS
    from sim.plant import SimPlant

    lo, hi = (a.ravel() for a in DEFAULT_BOUNDS.arrays())
    plant = SimPlant(patient, seed=PLANT_SEED)
    n = 0

    def params_of(v: np.ndarray) -> np.ndarray:
        return np.asarray(np.clip(lo + v * (hi - lo), lo, hi).reshape(4, 3).round(4))

    def f(v: np.ndarray) -> float:
        nonlocal n
        n += 1
        plant.apply(ImpedanceParams.from_array(params_of(v)))
        try:
            cs = plant.walk(1 + CYCLES)[1:]
        except PlantFaultError:  # fell: far outside any target
            return 100.0
        return score([c for c in cs if c.ok] or cs)

    v0 = (START_PARAMS.to_array().ravel() - lo) / (hi - lo)
    start = f(v0)
    res = minimize(f, v0, method="Powell", bounds=[(0.0, 1.0)] * 12,
                   options={"maxfev": max_evals, "xtol": 1e-2, "ftol": 1e-3})  # fmt: skip
    return start, float(res.fun), params_of(res.x), n


def reachable(patient: str, max_evals: int = MAX_EVALS) -> dict[str, float | int]:
    """{"start_rms_z", "best_rms_z", "evaluations"} for one patient (RMS z, 1 = band edge)."""
    from tuner.harmonic import mean_profile, profile_band_error
    from tuner.normative import load_curve

    curve = load_curve("adult_natural")

    def rms_z(cs: Sequence[Any]) -> float:
        prof = mean_profile([(c.knee_angle_deg, c.t_s, c.duration_s) for c in cs])
        return float(profile_band_error(prof, curve)["rms_z"])

    start, best, _, n = _search(patient, rms_z, max_evals)
    return {"start_rms_z": round(start, 3), "best_rms_z": round(best, 3), "evaluations": n}


def time_reachable(patient: str, max_evals: int = MAX_EVALS) -> dict[str, Any]:
    """The time-domain target set: score at START and at the best set found, that set's
    per-phase [peak error deg, timing error %] and whether every phase is in target there."""
    from app.session.observe import Targets, observe
    from plant.types import PHASES, ImpedanceParams
    from sim.params import DEFAULT_BOUNDS
    from sim.plant import SimPlant
    from tuner.normative import load_curve

    targets = Targets.of(load_curve("adult_natural"))

    def errors(cs: Sequence[Any]) -> tuple[np.ndarray, np.ndarray] | None:
        obs = observe(cs, targets, timing="stance_swing")
        return None if obs is None else (obs.peak_error_deg, obs.time_error_frac)

    def score(cs: Sequence[Any]) -> float:
        e = errors(cs)
        if e is None:
            return 100.0
        pe = np.maximum(np.abs(e[0]) - TIME_MARGIN[0], 0.0) / 1.5
        te = np.maximum(np.abs(e[1]) - TIME_MARGIN[1], 0.0) / 0.03
        return float(np.sum(pe**2 + te**2))

    start, best, params, n = _search(patient, score, max_evals)
    plant = SimPlant(patient, seed=PLANT_SEED + 1)  # the best set, walked again afresh
    plant.apply(ImpedanceParams.from_array(params))
    e = errors([c for c in plant.walk(1 + 2 * CYCLES)[1:] if c.ok])
    if e is None:
        return {"start_score": round(start, 3), "best_score": round(best, 3), "evaluations": n}
    ok = bool(np.all(np.abs(e[0]) <= 1.5) and np.all(np.abs(e[1]) <= 0.03))
    lo, hi = DEFAULT_BOUNDS.arrays()
    edge = (params - lo <= 0.01 * (hi - lo)) | (hi - params <= 0.01 * (hi - lo))
    names = ("K", "theta_e", "C")
    pairs = zip(e[0], e[1], strict=True)
    return {
        "at_bounds": [f"{ph}.{names[j]}" for i, ph in enumerate(PHASES) for j in range(3)
                      if edge[i, j]],
        "start_score": round(start, 3), "best_score": round(best, 3), "evaluations": n,
        "best_errors": [[round(float(p), 2), round(100 * float(t), 2)] for p, t in pairs],
        "in_target_at_best": ok,
    }  # fmt: skip


PREDICTOR_FIELDS = tuple(k for k in POPULATION if k in {f.name for f in fields(Patient)})
"""The drawn fields of sim.patients.POPULATION that a Patient carries (docs/tuning.md, "The
cohort"; BMI is drawn but stored as body_mass_kg)."""


def predictors(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One-variable logistic fits of reachability on each patient field (see the module
    docstring); rows need "patient" and "in_target_at_best". Strongest first."""
    from scipy.optimize import minimize
    from scipy.stats import chi2

    rows = [r for r in rows if "in_target_at_best" in r]
    y = np.array([bool(r["in_target_at_best"]) for r in rows], dtype=np.float64)
    if len(rows) < 3 or y.min() == y.max():
        raise ValueError("predictors: need at least 3 rows with both outcomes")
    pats = [get_patient(r["patient"]) for r in rows]

    def nll(w: np.ndarray, z: np.ndarray) -> float:
        s = w[0] + w[1] * z
        return float(np.sum(np.logaddexp(0.0, s) - y * s))

    base = nll(np.array([np.log(y.mean() / (1.0 - y.mean())), 0.0]), np.zeros_like(y))
    out = []
    for name in PREDICTOR_FIELDS:
        x = np.array([float(getattr(p, name)) for p in pats])
        z = (x - x.mean()) / x.std() if x.std() > 0 else np.zeros_like(x)
        fit = minimize(nll, np.zeros(2), args=(z,), method="BFGS")
        lr = max(0.0, 2.0 * (base - float(fit.fun)))
        out.append({
            "field": name, "coef_per_sd": round(float(fit.x[1]), 3), "lr_chi2": round(lr, 2),
            "p_value": round(float(chi2.sf(lr, 1)), 4),
            "mean_reachable": round(float(x[y == 1].mean()), 3),
            "mean_unreachable": round(float(x[y == 0].mean()), 3),
        })  # fmt: skip
    return sorted(out, key=lambda d: -d["lr_chi2"])


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[:1] == ["--predictors"] and len(args) == 2:
        with open(args[1]) as f:
            for row in predictors([json.loads(line) for line in f if line.strip()]):
                print(json.dumps(row))
        sys.exit(0)
    fn: Callable[[str], dict[str, Any]] = reachable
    if args[:2] == ["--target", "time"]:
        fn, args = time_reachable, args[2:]
    elif args[:2] == ["--target", "harmonic"]:
        args = args[2:]
    for name in args:
        print(json.dumps({"patient": name, **fn(name)}), flush=True)
