"""How close to its target a patient's knee can be tuned at all (docs/research/harmonic.md,
docs/research/tuning.md).

`python -m benchmarks.harmonic_reachable gen1_0 gen1_2 ...` prints, per patient (any
sim.patients.get_patient name), the whole-cycle RMS z-score of the mean knee profile
(research.whole_cycle.profile_band_error) at START_PARAMS and the lowest one a bounded Powell search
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


class Evaluator:
    """The score of one parameter set (v: the 12 parameters as fractions of their ranges):
    apply it and walk 1 + CYCLES cycles on one continuous sim plant (PLANT_SEED), the first
    discarded; a fall scores FALL_SCORE. `n` counts the evaluations."""

    def __init__(self, patient: str, score: Callable[[Sequence[Any]], float]) -> None:
        from sim.params import DEFAULT_BOUNDS, START_PARAMS
        from sim.plant import SimPlant

        self.lo, self.hi = (a.ravel() for a in DEFAULT_BOUNDS.arrays())
        self.v_start = (START_PARAMS.to_array().ravel() - self.lo) / (self.hi - self.lo)
        self.plant = SimPlant(patient, seed=PLANT_SEED)
        self.score = score
        self.n = 0

    def params_of(self, v: np.ndarray) -> np.ndarray:
        """Parameters (4, 3) in their units (rounded as a session stores them) of v."""
        p = np.clip(self.lo + np.asarray(v) * (self.hi - self.lo), self.lo, self.hi)
        return np.asarray(p.reshape(4, 3).round(4))

    def v_of(self, params: np.ndarray) -> np.ndarray:
        """The fractions of the ranges (12,) of parameters (4, 3)."""
        return np.asarray((np.asarray(params).ravel() - self.lo) / (self.hi - self.lo))

    def __call__(self, v: np.ndarray) -> float:
        from plant.types import ImpedanceParams, PlantFaultError

        self.n += 1
        self.plant.apply(ImpedanceParams.from_array(self.params_of(v)))
        try:
            cs = self.plant.walk(1 + CYCLES)[1:]
        except PlantFaultError:  # fell: far outside any target
            return FALL_SCORE
        return self.score([c for c in cs if c.ok] or cs)


FALL_SCORE = 100.0
"""The score of a set the patient falls with, or whose cycles give no observation."""


def _search(
    patient: str, score: Callable[[Sequence[Any]], float], max_evals: int
) -> tuple[float, float, np.ndarray, int]:
    """Powell over the 12 parameters (as fractions of their ranges) of score(cycles), from
    START_PARAMS. Returns (score at START, best score, best parameters (4, 3), evaluations)."""
    from scipy.optimize import minimize

    f = Evaluator(patient, score)
    start = f(f.v_start)
    res = minimize(f, f.v_start, method="Powell", bounds=[(0.0, 1.0)] * 12,
                   options={"maxfev": max_evals, "xtol": 1e-2, "ftol": 1e-3})  # fmt: skip
    return start, float(res.fun), f.params_of(res.x), f.n


def reachable(patient: str, max_evals: int = MAX_EVALS) -> dict[str, float | int]:
    """{"start_rms_z", "best_rms_z", "evaluations"} for one patient (RMS z, 1 = band edge)."""
    start, best, _, n = _search(patient, rms_z_score, max_evals)
    return {"start_rms_z": round(start, 3), "best_rms_z": round(best, 3), "evaluations": n}


def rms_z_score(cs: Sequence[Any]) -> float:
    """The whole-cycle RMS z-score of the mean knee profile of cycles (1 = band edge)."""
    from benchmarks.research.whole_cycle import profile_band_error
    from tuner.harmonic import mean_profile
    from tuner.normative import load_curve

    prof = mean_profile([(c.knee_angle_deg, c.t_s, c.duration_s) for c in cs])
    return float(profile_band_error(prof, load_curve("adult_natural"))["rms_z"])


def time_errors(cs: Sequence[Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """Per-phase (peak error deg, timing error as a cycle fraction) of cycles as a session
    observes them (stance/swing-normalised timing), None when they give no observation."""
    from app.session.observe import Targets, observe
    from tuner.normative import load_curve

    obs = observe(cs, Targets.of(load_curve("adult_natural")), timing="stance_swing")
    return None if obs is None else (obs.peak_error_deg, obs.time_error_frac)


def time_score(cs: Sequence[Any]) -> float:
    """Summed squared excess of each phase's errors over TIME_MARGIN, in target-set units
    (1.5 deg, 3 %); 0 inside the margin, FALL_SCORE without an observation."""
    e = time_errors(cs)
    if e is None:
        return FALL_SCORE
    pe = np.maximum(np.abs(e[0]) - TIME_MARGIN[0], 0.0) / 1.5
    te = np.maximum(np.abs(e[1]) - TIME_MARGIN[1], 0.0) / 0.03
    return float(np.sum(pe**2 + te**2))


def fresh_cycles(patient: str, params: np.ndarray) -> list[Any] | None:
    """The usable cycles of the set params (4, 3) walked again afresh: a new plant (seed
    PLANT_SEED + 1), 1 + 2 CYCLES cycles, the first discarded; None after a fall."""
    from plant.types import ImpedanceParams, PlantFaultError
    from sim.plant import SimPlant

    plant = SimPlant(patient, seed=PLANT_SEED + 1)
    plant.apply(ImpedanceParams.from_array(params))
    try:
        return [c for c in plant.walk(1 + 2 * CYCLES)[1:] if c.ok]
    except PlantFaultError:
        return None


def fresh_errors(patient: str, params: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """time_errors of the fresh walk of params (fresh_cycles)."""
    cs = fresh_cycles(patient, params)
    return None if cs is None else time_errors(cs)


def in_target(e: tuple[np.ndarray, np.ndarray]) -> bool:
    """Every phase in the sessions' target set: |peak| <= 1.5 deg and |timing| <= 3 %."""
    return bool(np.all(np.abs(e[0]) <= 1.5) and np.all(np.abs(e[1]) <= 0.03))


def errors_row(e: tuple[np.ndarray, np.ndarray]) -> list[list[float]]:
    """Per phase [peak error deg, timing error %], rounded for a report."""
    return [[round(float(p), 2), round(100 * float(t), 2)] for p, t in zip(*e, strict=True)]


def at_bounds(params: np.ndarray) -> list[str]:
    """Names ("SWE.theta_e") of the parameters within 1 % of their range of a bound."""
    from plant.types import PHASES
    from sim.params import DEFAULT_BOUNDS

    lo, hi = DEFAULT_BOUNDS.arrays()
    edge = (params - lo <= 0.01 * (hi - lo)) | (hi - params <= 0.01 * (hi - lo))
    names = ("K", "theta_e", "C")
    return [f"{ph}.{names[j]}" for i, ph in enumerate(PHASES) for j in range(3) if edge[i, j]]


def time_reachable(patient: str, max_evals: int = MAX_EVALS) -> dict[str, Any]:
    """The time-domain target set: score at START and at the best set found, that set's
    per-phase [peak error deg, timing error %] and whether every phase is in target there."""
    start, best, params, n = _search(patient, time_score, max_evals)
    e = fresh_errors(patient, params)
    if e is None:
        return {"start_score": round(start, 3), "best_score": round(best, 3), "evaluations": n}
    return {
        "at_bounds": at_bounds(params),
        "start_score": round(start, 3), "best_score": round(best, 3), "evaluations": n,
        "best_errors": errors_row(e),
        "in_target_at_best": in_target(e),
    }  # fmt: skip


PREDICTOR_FIELDS = tuple(k for k in POPULATION if k in {f.name for f in fields(Patient)})
"""The drawn fields of sim.patients.POPULATION that a Patient carries (docs/research/tuning.md, "The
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
