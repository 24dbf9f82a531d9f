"""Stage cost and normalisation of states and actions (Li et al. 2022, sections II-C, IV-C).

State x = [peak error / peak_deg, duration error / duration_frac] with duration errors as a
fraction of the cycle (0.03 = 3 %). Normalised action u = [dK / 0.05 (Nm/deg),
d(theta_e) / 0.5 (deg; 1.0 in SWF), dC / 0.0005 (Nm s/deg)], kept in the box [-1, 1]^m.
Stage cost g = x'Rs x + u'Ra u, defaults Rs = diag(1, 0.5), Ra = 0.01 I.

The early-stopping threshold 0.043 of the paper is the state cost at the edge of the target
set: x = [1.5 / 8, 0.03 / 0.24] = [0.1875, 0.125] gives 0.1875^2 + 0.5 * 0.125^2 = 0.04297
(see tolerance_edge_cost; checked in tests/tuner/test_costs.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PhaseScaling:
    """Normalisation factors of one phase.

    Attributes:
        peak_deg: peak-angle error that maps to a normalised state of 1, in deg.
        duration_frac: timing error (fraction of the cycle) that maps to 1.
        action: parameter change per unit normalised action: (dK in Nm/deg,
            dtheta_e in deg, dC in Nm s/deg).
    """

    peak_deg: float = 8.0
    duration_frac: float = 0.24
    action: tuple[float, ...] = (0.05, 0.5, 0.0005)

    def __post_init__(self) -> None:
        if not (self.peak_deg > 0 and self.duration_frac > 0):
            raise ValueError("PhaseScaling.peak_deg and duration_frac must be positive")
        if any(not a > 0 for a in self.action):
            raise ValueError(f"PhaseScaling.action={self.action}: every factor must be positive")


def default_scaling(phase_name: str) -> PhaseScaling:
    """The paper's scaling for phase STF, STE, SWF or SWE (theta_e factor 1.0 deg in SWF)."""
    if phase_name not in ("STF", "STE", "SWF", "SWE"):
        raise ValueError(f"unknown phase {phase_name!r}: use one of STF, STE, SWF, SWE")
    if phase_name == "SWF":
        return PhaseScaling(action=(0.05, 1.0, 0.0005))
    return PhaseScaling()


RANGE_STEPS = 30
"""Full normalised steps that cross a parameter's range under range_scaling."""


def range_scaling(
    phase_name: str, lower: ArrayLike, upper: ArrayLike, steps: int = RANGE_STEPS
) -> PhaseScaling:
    """The paper's scaling, with the K and C steps widened to (upper - lower) / steps where
    that is larger (theta_e keeps the paper's step).

    Why (docs/research/tuning.md): with the paper's 0.05 Nm/deg and 0.0005 Nm s/deg, crossing the
    sim's declared K and C ranges takes 80-380 full steps, so within 135 updates only
    theta_e moves; theta_e shifts peak angles but not peak times, and the timing errors
    that only K and C can move (SWE: damping delays the minimum) were out of reach.
    lower/upper: (K Nm/deg, theta_e deg, C Nm s/deg) bounds of the phase.
    """
    base = default_scaling(phase_name)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo) or steps < 1:
        raise ValueError("range_scaling: lower/upper must be (3,) with upper > lower; steps >= 1")
    span = (hi - lo) / steps
    act = (max(base.action[0], float(span[0])), base.action[1], max(base.action[2], float(span[2])))
    return PhaseScaling(base.peak_deg, base.duration_frac, act)


def _default_rs() -> FloatArray:
    return np.diag([1.0, 0.5])


def _default_ra() -> FloatArray:
    return 0.01 * np.eye(3)


@dataclass(frozen=True)
class CostWeights:
    """Weights of the stage cost g = x'Rs x + u'Ra u (Rs (n, n), Ra (m, m), both PSD)."""

    rs: FloatArray = field(default_factory=_default_rs)
    ra: FloatArray = field(default_factory=_default_ra)

    def __post_init__(self) -> None:
        for name in ("rs", "ra"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 2 or a.shape[0] != a.shape[1] or not np.allclose(a, a.T):
                raise ValueError(f"CostWeights.{name} must be a symmetric square matrix")
            if np.linalg.eigvalsh(a).min() < -1e-12:
                raise ValueError(f"CostWeights.{name} must be positive semidefinite")
            object.__setattr__(self, name, a)


def stage_floor(weights: CostWeights | None = None) -> tuple[float, ...]:
    """The diagonal of blkdiag(Rs, Ra): the floor a quadratic Q of this stage cost stays
    above (PICEConfig.q_floor). With linear dynamics and a PSD quadratic value V,
    Q(x, u) = g(x, u) + alpha V(x') has H = blkdiag(Rs, Ra) + alpha [A B]'P[A B], P PSD;
    in particular the action curvature is at least Ra, so the greedy gain stays bounded.
    Diagonal weights only (the product's are)."""
    w = weights if weights is not None else CostWeights()
    out: list[float] = []
    for name, a in (("rs", w.rs), ("ra", w.ra)):
        if not np.allclose(a, np.diag(np.diag(a))):
            raise ValueError(f"stage_floor: CostWeights.{name} must be diagonal")
        out += [float(v) for v in np.diag(a)]
    return tuple(out)


def stage_cost(x: ArrayLike, u: ArrayLike, weights: CostWeights | None = None) -> float:
    """g = x'Rs x + u'Ra u for normalised state x and action u (dimensionless)."""
    w = weights if weights is not None else CostWeights()
    xv = np.asarray(x, dtype=np.float64)
    uv = np.asarray(u, dtype=np.float64)
    if xv.shape != (w.rs.shape[0],) or uv.shape != (w.ra.shape[0],):
        raise ValueError(
            f"stage_cost: x {xv.shape} and u {uv.shape} must match Rs {w.rs.shape} "
            f"and Ra {w.ra.shape}"
        )
    return float(xv @ w.rs @ xv + uv @ w.ra @ uv)


def normalised_state(
    peak_error_deg: float, time_error_frac: float, scaling: PhaseScaling | None = None
) -> FloatArray:
    """x = [peak error / peak_deg, timing error / duration_frac], shape (2,)."""
    s = scaling if scaling is not None else PhaseScaling()
    return np.array([peak_error_deg / s.peak_deg, time_error_frac / s.duration_frac])


def action_to_delta(u: ArrayLike, scaling: PhaseScaling | None = None) -> FloatArray:
    """Parameter changes (dK Nm/deg, dtheta_e deg, dC Nm s/deg) for a normalised action u."""
    s = scaling if scaling is not None else PhaseScaling()
    uv = np.asarray(u, dtype=np.float64)
    if uv.shape != (len(s.action),):
        raise ValueError(f"action_to_delta: u has shape {uv.shape}, expected ({len(s.action)},)")
    return uv * np.asarray(s.action)


def delta_to_action(delta: ArrayLike, scaling: PhaseScaling | None = None) -> FloatArray:
    """Normalised action for parameter changes (dK Nm/deg, dtheta_e deg, dC Nm s/deg)."""
    s = scaling if scaling is not None else PhaseScaling()
    d = np.asarray(delta, dtype=np.float64)
    if d.shape != (len(s.action),):
        raise ValueError(f"delta_to_action: delta has shape {d.shape}, expected ({len(s.action)},)")
    return d / np.asarray(s.action)


def tolerance_edge_cost(
    peak_deg: float = 1.5,
    duration_frac: float = 0.03,
    scaling: PhaseScaling | None = None,
    weights: CostWeights | None = None,
) -> float:
    """State cost at the edge of the target set (zero action): 0.04297 with the defaults."""
    x = normalised_state(peak_deg, duration_frac, scaling)
    w = weights if weights is not None else CostWeights()
    return float(x @ w.rs @ x)
