"""A local linear model of every phase's errors over all 12 parameters, and its trust-region step.

Per-phase PICE treats each phase's three parameters as acting on that phase alone, but a
phase's peak and timing also move with its neighbours' parameters (docs/research/tuning.md: what
blocks is the coupling of peaks and timing across phases). This model is fitted on the
session's own updates: the parameters walked, z (12,) as fractions of their ranges, and the
errors they gave, y (2 per phase for the time state: peak / 1.5 deg and timing / 3 %, so the
target set is |y| <= 1), as y ~ a + J (z - z0) around the latest set z0, by ridge least
squares on the latest samples. Its step minimises the predicted cost (SessionModel.cost:
||y||^2, plus, on the outputs marked as tolerance units, a squared hinge that weighs every
error beyond an inner edge of its tolerance more) plus a proximal penalty inside the
parameters' bounds and a trust box (in fractions of the ranges) whose size follows how well
the model predicted its previous step.

Pure: numpy and scipy, deterministic (no random draws).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ModelConfig:
    """Settings of the session model (fractions are of each parameter's declared range)."""

    window: int = 40  # latest samples the model is fitted on
    min_samples: int = 16  # no model step before this many samples
    ridge: float = (
        1e-3  # ridge weight on J (squared range fractions): keeps a flat direction finite
    )
    prox: float = 0.5  # proximal weight on the step (per range fraction, squared)
    radius0: float = 0.08  # initial trust box half-width, fraction of the range
    radius_min: float = 0.02
    radius_max: float = 0.25
    min_gain: float = 0.1  # a step must promise this fraction of its cost
    # with a prior map (pre-training): fewer samples first, and the fit is pulled toward
    # the prior with this weight (squared range fractions) in place of the ridge toward 0
    prior_min_samples: int = 6
    prior_weight: float = 1e-2
    # the hinge on the outputs marked by SessionModel.edge (errors in tolerance units): every
    # |y| beyond hinge_edge (a fraction of the tolerance, inside it so that the noise of one
    # update does not carry a set at the edge out) adds hinge_weight * (|y| - hinge_edge)^2
    hinge_edge: float = 0.75
    hinge_weight: float = 10.0
    hinge_rounds: int = 8  # active-set rounds of the hinged step (each a bounded least squares)


@dataclass
class ModelStep:
    """A proposed change of all 12 parameters and why."""

    dz: FloatArray  # (12,) change in range fractions
    fitted: FloatArray  # (n_y,) errors the model fits at the current set
    predicted: FloatArray  # (n_y,) errors it predicts after the step
    radius: float  # trust box half-width used (range fraction)
    n_samples: int


@dataclass
class SessionModel:
    """The session's samples (z, y) and the trust region; state_dict() for crash resume."""

    cfg: ModelConfig = field(default_factory=ModelConfig)
    z: list[list[float]] = field(default_factory=list)
    y: list[list[float]] = field(default_factory=list)
    radius: float = -1.0  # < 0: cfg.radius0
    seen: int = 0  # samples added over the session (the window keeps the latest)
    pending: dict[str, Any] | None = None  # the last step taken: its y before and predicted
    prior: list[list[float]] | None = None  # (n_y, 12) prior J (pre-training), or none
    # (n_y,) True where the output is an error in tolerance units (|y| <= 1 is in target), so
    # the hinge of cfg applies; None: no hinge (the cost is ||y||^2). Set by the session from
    # its state kinds on every start and resume, so it is not part of state_dict().
    edge: list[bool] | None = None

    def cost(self, y: FloatArray) -> float:
        """The model's objective at errors y (n_y,): ||y||^2 plus the hinge on the edge
        outputs (cfg.hinge_weight * (|y| - cfg.hinge_edge)^2 where |y| > cfg.hinge_edge)."""
        y = np.asarray(y, dtype=np.float64)
        out = float(y @ y)
        if self.edge is not None:
            over = np.maximum(np.abs(y) - self.cfg.hinge_edge, 0.0)[np.asarray(self.edge)]
            out += self.cfg.hinge_weight * float(over @ over)
        return out

    def add(self, z: FloatArray, y: FloatArray) -> None:
        """Record the errors y measured under the parameters z (range fractions); when it
        ends a model step, grow or shrink the trust box by how well the step was predicted."""
        self.z.append([float(v) for v in z])
        self.y.append([float(v) for v in y])
        self.seen += 1
        del self.z[: -self.cfg.window], self.y[: -self.cfg.window]
        p, self.pending = self.pending, None
        if p is None:
            return
        before, pred = float(p["before"]), float(p["predicted"])
        # without a hinge, the sum as it always was (bit for bit)
        actual = float(np.sum(np.square(y))) if self.edge is None else self.cost(y)
        promised = before - pred
        ratio = (before - actual) / promised if promised > 0 else 0.0
        r = self.trust_radius
        if ratio > 0.5:
            r = min(self.cfg.radius_max, 1.5 * r)
        elif ratio < 0.1:
            r = max(self.cfg.radius_min, 0.5 * r)
        self.radius = r

    @property
    def trust_radius(self) -> float:
        return self.cfg.radius0 if self.radius < 0 else self.radius

    def fit(self) -> tuple[FloatArray, FloatArray] | None:
        """(a, J): fitted errors at the latest set and their Jacobian over the range
        fractions, or None with too few samples."""
        if self.prior is None:
            if len(self.z) < self.cfg.min_samples:
                return None
            return fit_local(np.asarray(self.z), np.asarray(self.y), self.cfg.ridge)
        if len(self.z) < self.cfg.prior_min_samples:
            return None
        j0 = np.asarray(self.prior, dtype=np.float64)
        return fit_local(np.asarray(self.z), np.asarray(self.y), self.cfg.prior_weight, j0)

    def propose(
        self,
        lo: FloatArray,
        hi: FloatArray,
        move_weight: FloatArray | None = None,
        free: NDArray[np.bool_] | None = None,
    ) -> ModelStep | None:
        """The step from the latest set, inside [lo, hi] (range fractions) and the trust box;
        None when there is no model yet or the step promises less than cfg.min_gain of the
        fitted cost (SessionModel.cost). move_weight (12,) scales the proximal penalty per
        parameter; free (12,) marks the parameters it may move (the others keep their value
        exactly)."""
        got = self.fit()
        if got is None:
            return None
        a, jac = got
        z0 = np.asarray(self.z[-1])
        r = self.trust_radius
        w = np.ones(z0.size) if move_weight is None else np.asarray(move_weight)
        f = np.ones(z0.size, dtype=bool) if free is None else np.asarray(free, dtype=bool)
        dz = np.zeros(z0.size)
        if not f.any():
            return None
        lo_d, hi_d = np.maximum(lo - z0, -r), np.minimum(hi - z0, r)
        prox = self.cfg.prox * w[f]
        if self.edge is None:
            dz[f] = trust_step(a, jac[:, f], lo_d[f], hi_d[f], prox)
        else:
            dz[f] = self.hinged_step(a, jac[:, f], lo_d[f], hi_d[f], prox)
        pred = a + jac @ dz
        before, after = self.cost(a), self.cost(pred)
        if before <= 0.0 or before - after < self.cfg.min_gain * before:
            return None
        return ModelStep(dz, a, pred, r, len(self.z))

    def hinged_step(
        self, a: FloatArray, jac: FloatArray, lo: FloatArray, hi: FloatArray, prox: FloatArray
    ) -> FloatArray:
        """argmin cost(a + J d) + sum(prox * d^2) over lo <= d <= hi. The hinge is
        quadratic on each side of its edge, so for a fixed set of outputs past it (and their
        signs) the problem is a bounded least squares with those outputs pulled toward
        +-hinge_edge too; the set is that of the previous round's prediction, starting from
        the plain ||y||^2 step, and the best step found by the true objective is kept."""
        edge = np.asarray(self.edge, dtype=bool)
        c = self.cfg

        def total(d: FloatArray) -> float:
            return self.cost(a + jac @ d) + float(prox @ np.square(d))

        best = trust_step(a, jac, lo, hi, prox)
        best_f = total(best)
        d = best
        seen: set[bytes] = set()
        for _ in range(c.hinge_rounds):
            pred = a + jac @ d
            act = edge & (np.abs(pred) > c.hinge_edge)
            key = (act * np.sign(pred)).astype(np.int8).tobytes()
            if key in seen:
                break
            seen.add(key)
            g = np.sqrt(c.hinge_weight)
            a2 = np.concatenate([a, g * (a[act] - c.hinge_edge * np.sign(pred[act]))])
            d = trust_step(a2, np.vstack([jac, g * jac[act]]), lo, hi, prox)
            f = total(d)
            if f < best_f:
                best, best_f = d, f
        return best

    def judge(self, dz: FloatArray) -> tuple[float, float] | None:
        """(fitted cost at the latest set, predicted cost after the step dz (12,), in range
        fractions; SessionModel.cost), or None with no model yet: how the session's own
        evidence rates a step it did not propose."""
        got = self.fit()
        if got is None:
            return None
        a, jac = got
        pred = a + jac @ np.asarray(dz, dtype=np.float64)
        return self.cost(a), self.cost(pred)

    def taken(self, step: ModelStep) -> None:
        """The step was applied: judge it by the next measurement (add)."""
        self.pending = {
            "before": self.cost(step.fitted),
            "predicted": self.cost(step.predicted),
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            "z": self.z, "y": self.y, "radius": self.radius, "seen": self.seen,
            "pending": self.pending, "prior": self.prior,
        }  # fmt: skip

    @classmethod
    def from_state_dict(cls, d: dict[str, Any], cfg: ModelConfig | None = None) -> SessionModel:
        return cls(
            cfg or ModelConfig(),
            [list(map(float, r)) for r in d["z"]],
            [list(map(float, r)) for r in d["y"]],
            float(d["radius"]),
            int(d["seen"]),
            d.get("pending"),
            d.get("prior"),
        )


def fit_local(
    z: FloatArray, y: FloatArray, ridge: float, prior: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Ridge fit y_j ~ a + J (z_j - z_last) over the samples (rows); returns (a, J) with J of
    shape (n_y, n_z). The intercept is not penalised, so a is the denoised error at the
    latest set. prior (n_y, n_z): the ridge pulls J toward it instead of toward 0."""
    d = z - z[-1]
    n, m = d.shape
    x = np.hstack([np.ones((n, 1)), d])
    reg = np.diag(np.r_[0.0, np.full(m, ridge)])
    rhs = x.T @ y
    if prior is not None:
        rhs = rhs + reg @ np.vstack([np.zeros((1, y.shape[1])), prior.T])
    coef = np.linalg.solve(x.T @ x + reg, rhs)
    return coef[0], coef[1:].T


def phase_response(x: FloatArray, u: FloatArray, x_next: FloatArray) -> FloatArray:
    """B (n_x, n_u): least-squares x_next - x ~ c + B u over a phase's transitions (rows),
    the mean response of the phase's state to its own action (pre-training samples)."""
    a = np.hstack([np.ones((u.shape[0], 1)), u])
    coef, *_ = np.linalg.lstsq(a, x_next - x, rcond=None)
    return np.asarray(coef[1:].T, dtype=np.float64)


def trust_step(
    a: FloatArray, jac: FloatArray, lo: FloatArray, hi: FloatArray, prox: FloatArray
) -> FloatArray:
    """argmin ||a + J d||^2 + sum(prox * d^2) over lo <= d <= hi (bounded least squares)."""
    mat = np.vstack([jac, np.diag(np.sqrt(prox))])
    rhs = np.concatenate([-a, np.zeros(jac.shape[1])])
    hi = np.maximum(hi, lo + 1e-12)  # lsq_linear needs lo < hi (a set on its bound: lo = 0)
    res = lsq_linear(mat, rhs, bounds=(lo, hi), method="bvls")
    return np.asarray(np.clip(res.x, lo, hi), dtype=np.float64)
