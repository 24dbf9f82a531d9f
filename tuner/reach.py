"""Out of reach: evidence from a session's own samples that a phase's target cannot be met.

A false "out of reach" on a patient whose target can be met is a failure (the clinician may
stop the session or give up a target), so the test is conservative: a (phase, feature) is
called out of reach only when all of these hold (docs/research/tuning.md "Out of reach"):

1. at least MIN_SAMPLES updates were walked and the phase was never in its target set;
2. each of the phase's own three parameters was walked over at least MIN_COVER of its
   declared range (a narrow exploration says nothing of the rest of the range);
3. the feature never came within its tolerance on the side of the target it misses: every
   sample lies on one side outside the tolerance, or, when the feature did come in, every
   sample whose *other* feature was in tolerance lies on that side (the peak-and-timing
   coupling: where the timing comes in, the peak leaves);
4. a linear model of the phase's peak and timing errors in its own three parameters, fitted
   to the samples, says that the feature cannot come within its tolerance (plus MARGIN_SD
   SDs of a new measurement there, the fit's own uncertainty included) anywhere in the
   explored box widened by TRUST_WIDEN of each parameter's range (clipped to the plant's
   bounds) while the other feature stays within its tolerance (plus MARGIN_SD residual
   SDs): a linear program;
5. for a peak, a linear model of the same errors in all twelve parameters says the same over
   the twelve-parameter explored box widened likewise. A knee's peak angle saturates (held
   by a hard stop, the foot or the other joints) and a neighbour's parameters move it, so a
   flat response in the phase's own parameters says little. Replayed on the sim's sessions
   the one diagnosis refuted later in its session was a peak, which this criterion removes;
   asked of timings too, it also removed the three timing diagnoses of patients no search
   brings in (docs/research/tuning.md "Out of reach"), so timings do without it.

The nearest achievable value is the nearest to the target of the two models' optima and
the best sample. The likely cause names what a clinician can act on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

from tuner.features import PHASES
from tuner.rules import TargetSet

FloatArray = NDArray[np.float64]
MIN_SAMPLES = 30
"""Updates walked before any diagnosis (docs/research/tuning.md "Out of reach": from 20 on, most
diagnoses on the sim cohort were refuted later in the same session)."""
MIN_COVER = 0.3
"""Fraction of its declared range each of the phase's own parameters must have been walked
over before the phase is examined: a narrower exploration says nothing of the rest of the
range (below 0.3, most diagnoses on the sim cohort were refuted later in the same session;
docs/research/tuning.md "Out of reach")."""
TRUST_WIDEN = 0.1
"""Fraction of each parameter's range by which the explored box is widened for the model."""
MIN_CONDITIONED = 5
"""Samples with the other feature in tolerance that criterion 2's conditional form needs."""
RIDGE = 1e-3
"""Ridge weight of the linear model on parameters normalised to [0, 1] by their range."""
MARGIN_SD = 2.0
"""Residual SDs of slack given to the model before it may call a feature out of reach."""
PARAM_NAMES = ("K", "theta_e", "C")


@dataclass(frozen=True)
class Blocked:
    """One feature of one phase out of reach.

    Attributes:
        phase: STF, STE, SWF or SWE.
        feature: "peak" (deg) or "timing" (fraction of the cycle).
        target: the target value (deg, or cycle fraction).
        achievable: the nearest value the session's evidence says can be reached (same unit).
        tolerance: the tolerance it misses by more than (same unit).
        at_bound: parameters of the phase at the plant's bound at the model's optimum.
        coupled: the feature did come within its tolerance, but never with the other one.
    """

    phase: str
    feature: str
    target: float
    achievable: float
    tolerance: float
    at_bound: tuple[str, ...] = ()
    coupled: bool = False

    @property
    def direction(self) -> str:
        if self.feature == "timing":
            return "early" if self.achievable < self.target else "late"
        return "low" if self.achievable < self.target else "high"


@dataclass(frozen=True)
class Diagnosis:
    """What is out of reach, and the likely cause (kind and a clinician's sentence)."""

    blocked: tuple[Blocked, ...]
    cause: str  # "timing_shift" | "bounds" | "coupling" | "impedance"
    explanation: str


def _fit(x: FloatArray, y: FloatArray) -> tuple[FloatArray, float, FloatArray]:
    """Ridge fit y ~ w0 + x w (intercept not penalised); returns (w, residual SD, the
    inverse normal matrix used for the standard error of a prediction)."""
    n, d = x.shape
    a = np.hstack([np.ones((n, 1)), x])
    reg = RIDGE * np.eye(d + 1)
    reg[0, 0] = 0.0
    inv = np.asarray(np.linalg.inv(a.T @ a + reg), dtype=np.float64)
    w = np.asarray(inv @ (a.T @ y), dtype=np.float64)
    r = y - a @ w
    dof = max(n - (d + 1), 1)
    return w, float(np.sqrt(float(r @ r) / dof)), inv


def _pred_sd(sd: float, inv: FloatArray, p: FloatArray) -> float:
    """SD of a new measurement at p: the residual SD and the fit's own uncertainty there
    (large far from the explored parameters, which keeps extrapolation conservative)."""
    a = np.concatenate(([1.0], p))
    return float(sd * np.sqrt(1.0 + float(a @ inv @ a)))


def _best_in_box(
    wf: FloatArray,
    sign: float,
    wg: FloatArray,
    g_tol: float,
    box: tuple[FloatArray, FloatArray],
) -> tuple[float, FloatArray] | None:
    """max over p in box of sign * f(p) subject to |g(p)| <= g_tol, f and g linear
    (w0 + p w); None when the constraint cannot be met in the box."""
    lo, hi = box
    c = -sign * wf[1:]
    a_ub = np.vstack([wg[1:], -wg[1:]])
    b_ub = np.array([g_tol - wg[0], g_tol + wg[0]])
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=list(zip(lo, hi, strict=True)), method="highs")
    if res.status != 0:
        return None
    p = np.asarray(res.x, dtype=np.float64)
    return float(wf[0] + p @ wf[1:]), p


def _one_sided(e: FloatArray, tol: float) -> float:
    """+1 when every error is above +tol, -1 when every one is below -tol, else 0."""
    if e.size and bool(np.all(e > tol)):
        return 1.0
    if e.size and bool(np.all(e < -tol)):
        return -1.0
    return 0.0


def _model_best(
    x: FloatArray,
    e: FloatArray,
    sign: float,
    e_other: FloatArray,
    g_tol: float,
    box: tuple[FloatArray, FloatArray],
) -> tuple[float, float, FloatArray] | None:
    """The linear model's nearest value of the feature to the target in the box while the
    other feature stays within g_tol (plus MARGIN_SD residual SDs): (value, SD of a new
    measurement there, parameters); None when the other feature cannot be met there."""
    wf, sf, inv_f = _fit(x, e)
    wg, sg, _ = _fit(x, e_other)
    # toward the target: maximise -sign * f (f above the target when sign = +1)
    best = _best_in_box(wf, -sign, wg, g_tol + MARGIN_SD * sg, box)
    if best is None:
        return None
    return best[0], _pred_sd(sf, inv_f, best[1]), best[1]


def _widened(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The box the samples x (range fractions) explored, widened by TRUST_WIDEN of each
    range and clipped to the declared range."""
    lo, hi = x.min(axis=0), x.max(axis=0)
    return np.clip(lo - TRUST_WIDEN, 0.0, 1.0), np.clip(hi + TRUST_WIDEN, 0.0, 1.0)


def _at_bound(p: FloatArray) -> tuple[str, ...]:
    edge = (np.abs(p) < 1e-6) | (np.abs(p - 1.0) < 1e-6)
    return tuple(n for n, b in zip(PARAM_NAMES, edge, strict=True) if b)


def _phase_blocked(
    i: int,
    xn: FloatArray,
    err_peak: FloatArray,
    err_time: FloatArray,
    target: tuple[float, float],
    tol: TargetSet,
) -> list[Blocked]:
    """The features of phase i out of reach. The model is in the phase's own three
    parameters (what the phase's learner moves; the other phases' moves are in the
    residual and widen the margin), over the explored box widened by TRUST_WIDEN; a peak
    also needs the model in all twelve (criterion 5)."""
    ep, et = err_peak[:, i], err_time[:, i]
    hit = (np.abs(ep) <= tol.peak_deg) & (np.abs(et) <= tol.duration_frac)
    if bool(hit.any()):
        return []
    own = xn[:, 3 * i : 3 * i + 3]
    if bool(np.any(np.ptp(own, axis=0) < MIN_COVER)):
        return []
    box = _widened(own)
    out: list[Blocked] = []
    feats = (
        ("timing", et, tol.duration_frac, ep, tol.peak_deg, target[1]),
        ("peak", ep, tol.peak_deg, et, tol.duration_frac, target[0]),
    )
    for name, e, f_tol, e_other, g_tol, tgt in feats:
        sign = _one_sided(e, f_tol)
        pool, conditional = e, sign == 0.0
        if conditional:
            cond = e[np.abs(e_other) <= g_tol]
            if cond.size < MIN_CONDITIONED:
                continue
            sign, pool = _one_sided(cond, f_tol), cond
            if sign == 0.0:
                continue
        best = _model_best(own, e, sign, e_other, g_tol, box)
        if best is None:
            continue  # the other feature is what the model cannot meet: its own check
        if sign * best[0] - MARGIN_SD * best[1] <= f_tol:
            continue  # the model finds a way in: not out of reach
        near = min(float(pool[np.argmin(sign * pool)]), best[0], key=abs)
        if name == "peak":  # criterion 5
            wide = _model_best(xn, e, sign, e_other, g_tol, _widened(xn))
            if wide is None or sign * wide[0] - MARGIN_SD * wide[1] <= f_tol:
                continue  # moving the other phases' parameters too finds a way in
            near = min(near, wide[0], key=abs)
        at_bound = _at_bound(best[2])
        out.append(Blocked(PHASES[i], name, tgt, tgt + near, f_tol, at_bound, conditional))
    if len(out) == 2 and any(b.coupled for b in out):
        # met together they are not, each alone they are: moving the one that misses by the
        # smaller part of its tolerance is enough
        return [min(out, key=lambda b: abs(b.achievable - b.target) / b.tolerance)]
    return out


def _cause(
    blocked: Sequence[Blocked], err_time: FloatArray, tols: Sequence[TargetSet]
) -> tuple[str, str]:
    recent = np.median(err_time[-10:], axis=0)
    timing = [b for b in blocked if b.feature == "timing"]
    if timing and len(timing) == len(blocked) and len({b.direction for b in timing}) == 1:
        d = timing[0].direction
        sign = -1.0 if d == "early" else 1.0
        # early (late) by at least a third of the phase's tolerance: more than the noise
        same = [PHASES[j] for j in range(4) if sign * recent[j] > tols[j].duration_frac / 3]
        if len(same) >= 3:
            return (
                "timing_shift",
                f"the peaks of {', '.join(same)} all come {d} while the peaks' angles can be "
                "met: the gait's timing is set by the whole body (alignment, posture, socket, "
                "foot) more than by the knee's impedance; a matter for the prosthetist",
            )
    bound = [b for b in blocked if b.at_bound]
    if bound:
        b = bound[0]
        return (
            "bounds",
            f"{b.phase} {b.feature}: its {', '.join(b.at_bound)} sits at the knee's bound "
            "at the nearest achievable set; the knee's impedance range limits it",
        )
    names = ", ".join(f"{b.phase} {b.feature}" for b in blocked)
    if any(b.coupled for b in blocked):
        return (
            "coupling",
            f"{names}: the peak and the timing cannot be met together with this knee's "
            "impedance (where one comes into range the other leaves it)",
        )
    return (
        "impedance",
        f"{names}: no impedance of the phase in or near the range tried brings it in; "
        "the rest of the gait (alignment, the other phases) sets it",
    )


def diagnose(
    params: FloatArray,
    peak_deg: FloatArray,
    time_frac: FloatArray,
    target_peak_deg: FloatArray,
    target_time_frac: FloatArray,
    tolerances: Sequence[TargetSet],
    lower: FloatArray,
    upper: FloatArray,
    phases: Sequence[int] = (0, 1, 2, 3),
) -> Diagnosis | None:
    """The out-of-reach diagnosis of a session's samples, or None when the evidence does not
    show one (see the module docstring).

    Args:
        params: (n, 12) the parameters each update was walked under (K Nm/deg, theta_e deg,
            C Nm s/deg per phase, STF..SWE).
        peak_deg, time_frac: (n, 4) the measured peak angles (deg) and times (cycle
            fraction) of those updates.
        target_peak_deg, target_time_frac: (4,) the target (tuner.target.Target.absolute).
        tolerances: (4,) the target's tolerances.
        lower, upper: (12,) the plant's bounds in the units of params.
        phases: indices of the phases to examine (tuned ones, time features).
    """
    x = np.asarray(params, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 12 or x.shape[0] < MIN_SAMPLES:
        return None
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    span = np.where(hi > lo, hi - lo, 1.0)
    xn = (x - lo) / span
    ep = np.asarray(peak_deg, dtype=np.float64) - np.asarray(target_peak_deg, dtype=np.float64)
    et = np.asarray(time_frac, dtype=np.float64) - np.asarray(target_time_frac, dtype=np.float64)
    blocked: list[Blocked] = []
    for i in phases:
        tgt = (float(target_peak_deg[i]), float(target_time_frac[i]))
        blocked += _phase_blocked(i, xn, ep, et, tgt, tolerances[i])
    if not blocked:
        return None
    cause, text = _cause(blocked, et, tolerances)
    return Diagnosis(tuple(blocked), cause, text)
