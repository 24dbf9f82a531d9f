"""PICE configuration, transition buffers and the offline off-policy trainer (Algorithm 1).

Offline PICE (Li et al. 2022, Algorithm 1): on a fixed buffer of (x, u, g, x') samples,
repeat {u'_n = pi_i(x'_n); evaluate pi_i by the PSD-constrained variational inequality;
pi_{i+1} = greedy box-QP policy of the new Q} until ||r_i - r_(i-1)||_2 <= offline_tol or
max_policy_iterations evaluations.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tuner.boxqp import BoxQPPolicy
from tuner.evaluation import Evaluation, lstd_system, solve_lstsq, solve_newton, solve_projected
from tuner.quadratic import n_basis, split_r, svec

FloatArray = NDArray[np.float64]
Policy = Callable[[FloatArray], FloatArray]
SOLVERS = ("newton", "projected", "lstsq")


class TunerInputError(ValueError):
    """Bad input to a trainer; the message names the field and the fix."""


PROJECTED_MAX_ITER = 200_000
"""Iteration cap of the projected solver (the paper's iteration, solver "projected")."""


@dataclass(frozen=True)
class OnlineSolve:
    """How one online evaluation is solved (tuner.online.OnlinePICE).

    Attributes:
        step_budget: Newton steps (over all runs of tuner.newton.solve_newton, and over the
            retried solves) one online update may take; bounds its worst case (32 steps:
            2.2 ms CPU, benchmarks/bench_tuner.py). An evaluation that runs out is
            uncertified and not deployed. None: no budget. Offline training has none.
        prox: proximal weight of an online evaluation towards the current Q (see
            evaluate). On the sim's 15-sample batches without it, 8 of 8 STF and STE
            evaluations of a session ended on the ball edge; with 0.01, none
            (docs/research/tuning.md).
        prox_growth, prox_retries: an online evaluation that ends on the ball edge or
            uncertified is solved again with the proximal weight times prox_growth, at
            most prox_retries times; the first solve may take half of step_budget, the
            retries what is left. 1.0: no retry (the evaluation is refused). On 32 cohort
            patients the retries cut refused evaluations from 186 to 27 (docs/research/tuning.md,
            fix 8).
    """

    step_budget: int | None = 32
    prox: float = 0.01
    prox_growth: float = 10.0
    prox_retries: int = 2

    def __post_init__(self) -> None:
        for name, ok, fix in (
            ("prox", self.prox >= 0.0, "use a weight >= 0"),
            ("prox_growth", self.prox_growth >= 1.0, "use a factor >= 1"),
            ("prox_retries", self.prox_retries >= 0, "use a count >= 0"),
        ):
            if not ok:
                raise TunerInputError(f"PICEConfig.online.{name}={getattr(self, name)!r}: {fix}")


LEGACY_ONLINE_KEYS = {
    "online_step_budget": "step_budget",
    "online_prox": "prox",
    "online_prox_growth": "prox_growth",
    "online_prox_retries": "prox_retries",
}
"""Flat keys of a PICEConfig dict stored before OnlineSolve: their OnlineSolve field."""
LEGACY_FIXED_KEYS = ("offline_prox", "projected_max_iter")
"""Keys of a stored PICEConfig dict that no caller ever set (always 0 and PROJECTED_MAX_ITER)."""


@dataclass(frozen=True)
class PICEConfig:
    """Settings of PICE (defaults of the paper where it gives one).

    Attributes:
        n_state: state dimension n (2 for time features, 2N+1 for harmonics).
        n_action: action dimension m (3: dK, dtheta_e, dC normalised).
        discount: discount factor alpha.
        ball_radius: radius delta of the ball bounding E (||H||_F + constant).
        batch_size: online batch Nb (samples per policy update). An evaluation has
            (n+m)(n+m+1)/2 unknowns (15 for n = 2, m = 3; 136 for 13 harmonics): use a
            batch at least that large, or the inequality has many solutions.
        offline_tol: offline stop when ||r_i - r_(i-1)||_2 <= this.
        max_policy_iterations: cap on offline evaluations.
        exploration_std: std of Gaussian noise added to the normalised action while online
            learning is active (then clipped to [-1, 1]); evaluation needs it (with u = pi(x)
            exactly the quadratic features are rank deficient).
        solver: "newton" (semismooth Newton, default), "projected" (the paper's iteration)
            or "lstsq" (unconstrained LSTD-Q: the LSPI baseline).
        eval_tol: relative natural residual that certifies an evaluation.
        constant_feature: add a constant basis function (noise makes Q affine: with it the H
            error floor is lower and stopping more reliable). None (default) =
            automatic: used when the data hold at least 3x as many samples as unknowns
            (offline buffers such as 135 samples), not for the paper's online batch of 15,
            where 16 unknowns would be underdetermined. True/False force it.
        early_stop_cost: mean stage cost below which online learning stops (0.043).
        early_stop_confidence: confidence level of the slope interval (0.95).
        online: how an online evaluation is solved (OnlineSolve: step budget, proximal
            weight and its retries).
        q_floor: the diagonal of a floor L (length n + m) that H must stay above, H - L
            PSD, instead of H PSD; the ball then bounds ||H - L||. With L = blkdiag(Rs, Ra),
            the stage cost's weights, this is exact for the model PICE assumes: with linear
            dynamics and a PSD quadratic value V, Q = g + alpha V(x') has
            H = blkdiag(Rs, Ra) + alpha M with M PSD. () here: the paper's H PSD; every
            session learner is floored (tuner.statekind.StateKind.config).
    """

    n_state: int = 2
    n_action: int = 3
    discount: float = 0.9
    ball_radius: float = 100.0
    batch_size: int = 15
    offline_tol: float = 1e-4
    max_policy_iterations: int = 50
    exploration_std: float = 0.3
    solver: str = "newton"
    eval_tol: float = 1e-10
    constant_feature: bool | None = None
    early_stop_cost: float = 0.043
    early_stop_confidence: float = 0.95
    online: OnlineSolve = OnlineSolve()
    q_floor: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_floor", tuple(float(v) for v in self.q_floor))
        checks: list[tuple[str, bool, str]] = [
            ("n_state", self.n_state >= 1, "use a positive integer"),
            ("n_action", self.n_action >= 1, "use a positive integer"),
            ("discount", 0.0 <= self.discount < 1.0, "use a value in [0, 1)"),
            ("ball_radius", self.ball_radius > 0.0, "use a positive radius"),
            ("batch_size", self.batch_size >= 2, "use at least 2 samples per batch"),
            ("offline_tol", self.offline_tol > 0.0, "use a positive tolerance"),
            ("max_policy_iterations", self.max_policy_iterations >= 1, "use >= 1"),
            ("exploration_std", self.exploration_std >= 0.0, "use a std >= 0"),
            ("solver", self.solver in SOLVERS, f"use one of {SOLVERS}"),
            ("eval_tol", self.eval_tol > 0.0, "use a positive tolerance"),
            (
                "q_floor",
                not self.q_floor
                or (
                    len(self.q_floor) == self.n_state + self.n_action
                    and all(v >= 0.0 for v in self.q_floor)
                ),
                "use () or n_state + n_action values >= 0",
            ),
            ("early_stop_confidence", 0.0 < self.early_stop_confidence < 1.0, "use (0, 1)"),
        ]
        for name, ok, fix in checks:
            if not ok:
                raise TunerInputError(f"PICEConfig.{name}={getattr(self, name)!r}: {fix}")

    def uses_constant(self, n_samples: int) -> bool:
        """Whether evaluations on n_samples samples use the constant feature."""
        if self.constant_feature is not None:
            return self.constant_feature
        return n_samples >= 3 * n_basis(self.k, True)

    @property
    def k(self) -> int:
        """Dimension of z = [x; u]."""
        return self.n_state + self.n_action

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of the settings (q_floor as a list, as JSON gives it back)."""
        d = asdict(self)
        d["q_floor"] = list(self.q_floor)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PICEConfig:
        """The settings of to_dict; a dict stored before OnlineSolve (flat online_* keys,
        offline_prox and projected_max_iter at their only values) reads the same."""
        d = {k: v for k, v in d.items() if k not in LEGACY_FIXED_KEYS}
        online = dict(d.pop("online", None) or {})
        for old, new in LEGACY_ONLINE_KEYS.items():
            if old in d:
                online[new] = d.pop(old)
        return cls(**d, online=OnlineSolve(**online))


@dataclass(frozen=True)
class Transitions:
    """A buffer of samples: x (N, n), u (N, m), g (N,), x_next (N, n), all finite."""

    x: FloatArray
    u: FloatArray
    g: FloatArray
    x_next: FloatArray

    def __post_init__(self) -> None:
        arrs = {
            k: np.asarray(getattr(self, k), dtype=np.float64) for k in ("x", "u", "g", "x_next")
        }
        x, u, g, xn = arrs["x"], arrs["u"], arrs["g"], arrs["x_next"]
        if x.ndim != 2 or u.ndim != 2 or g.ndim != 1 or xn.shape != x.shape:
            raise TunerInputError(
                f"Transitions: x {x.shape}, u {u.shape}, g {g.shape}, x_next {xn.shape}; "
                "give x (N, n), u (N, m), g (N,), x_next (N, n)"
            )
        if not (x.shape[0] == u.shape[0] == g.shape[0]) or x.shape[0] == 0:
            raise TunerInputError(
                "Transitions: x, u, g, x_next need the same number N >= 1 of rows"
            )
        for k, a in arrs.items():
            if not np.all(np.isfinite(a)):
                raise TunerInputError(f"Transitions.{k} holds NaN or inf; drop those samples")
            object.__setattr__(self, k, a)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def check(self, config: PICEConfig) -> None:
        """Raise TunerInputError if the dimensions do not match config."""
        if self.x.shape[1] != config.n_state or self.u.shape[1] != config.n_action:
            raise TunerInputError(
                f"Transitions have n={self.x.shape[1]}, m={self.u.shape[1]} but PICEConfig has "
                f"n_state={config.n_state}, n_action={config.n_action}; make them agree"
            )


def zero_policy(m: int) -> Policy:
    """The always-admissible initial policy u = 0."""

    def pol(x: FloatArray) -> FloatArray:
        return np.zeros((np.atleast_2d(x).shape[0], m))

    return pol


def evaluate(
    data: Transitions,
    policy: Policy,
    config: PICEConfig,
    r0: FloatArray | None = None,
    solver: str | None = None,
    max_steps: int | None = None,
    prox: float = 0.0,
) -> Evaluation:
    """Evaluate `policy` on `data` (off- or on-policy) with the configured solver.

    r0 (a warm start) may carry the constant or not; it is adapted to the layout used.
    max_steps: Newton step budget (tuner.newton.solve_newton), None for none.
    prox: weight of a proximal term towards r0 (relative to ||A_hat||): the inequality is
        solved for A_hat + mu I and b_hat + mu r0 with mu = prox ||A_hat||_2, so directions
        the batch does not determine stay at the previous Q instead of running to the ball
        edge (see OnlineSolve.prox). 0 (default) is the paper's evaluation.
    """
    use_c = config.uses_constant(len(data))
    a, b = lstd_system(
        data.x, data.u, data.g, data.x_next, policy(data.x_next), config.discount, use_c
    )
    if r0 is not None and r0.shape[0] != b.shape[0]:
        r0 = np.append(r0, 0.0) if use_c else r0[:-1]
    kind = solver or config.solver
    if prox > 0.0 and r0 is not None:
        mu = prox * float(np.linalg.norm(a, 2))
        a = a + mu * np.eye(a.shape[0])
        b = b + mu * r0
    if config.q_floor and kind != "lstsq":  # solve over L + E: r = floor + r', r' in E
        floor = _floor_r(config.q_floor, use_c)
        b = b - a @ floor
        r0 = None if r0 is None else r0 - floor
        ev = _solve(a, b, config, kind, use_c, r0, max_steps)
        r = ev.r + floor
        h, c = split_r(r, config.k, use_c)
        return replace(ev, r=r, H=h, constant=c, floor=floor)
    return _solve(a, b, config, kind, use_c, r0, max_steps)


@lru_cache(maxsize=32)
def _floor_r(q_floor: tuple[float, ...], use_c: bool) -> FloatArray:
    """The basis vector of the floor diag(q_floor) (read-only; once per floor and layout, not
    once per evaluation)."""
    r = r_of(np.diag(np.asarray(q_floor, dtype=np.float64)), 0.0, use_c)
    r.setflags(write=False)
    return r


def _solve(
    a: FloatArray,
    b: FloatArray,
    config: PICEConfig,
    kind: str,
    use_c: bool,
    r0: FloatArray | None,
    max_steps: int | None,
) -> Evaluation:
    if kind == "lstsq":
        return solve_lstsq(a, b, config.k, use_c)
    if kind == "projected":
        return solve_projected(
            a,
            b,
            config.k,
            config.ball_radius,
            use_c,
            r0,
            config.eval_tol,
            PROJECTED_MAX_ITER,
        )
    return solve_newton(
        a, b, config.k, config.ball_radius, use_c, r0, config.eval_tol, max_steps=max_steps
    )


BALL_EDGE_REL: float = 1e-6
"""An evaluation with ||r|| >= (1 - BALL_EDGE_REL) delta ends on the ball edge."""


def on_ball_edge(r: ArrayLike, radius: float) -> bool:
    """Whether a solution r lies on the boundary ||r|| = delta of the trust ball.

    There the ball constraint, not the data, fixed the answer: such an evaluation has
    ||H|| = 100 where a typical ||H|| is 3-5 (docs/research/tuning.md, fix 1), and its greedy
    policy pushes actions to the box corners. Such Q matrices are not deployed.
    """
    return bool(np.linalg.norm(np.asarray(r, dtype=np.float64)) >= (1.0 - BALL_EDGE_REL) * radius)


def r_of(h: ArrayLike, constant: float, use_constant: bool) -> FloatArray:
    """Basis vector for (H, constant) with or without the constant feature."""
    r = svec(h)
    return np.append(r, constant) if use_constant else r


@dataclass
class OfflineResult:
    """Outcome of offline PICE.

    Attributes:
        H: (n+m, n+m) symmetric PSD matrix of the final Q(x, u) = z'Hz + constant.
        constant: constant term of the final Q.
        iterations: number of policy evaluations performed.
        converged: ||r_i - r_(i-1)|| <= offline_tol was reached.
        r_change: the last ||r_i - r_(i-1)||_2 (inf after one evaluation).
        evaluations: every evaluation (residuals, solver iterations, flags).
    """

    H: FloatArray
    constant: float
    iterations: int
    converged: bool
    r_change: float
    n_state: int
    evaluations: list[Evaluation] = field(default_factory=list)

    @property
    def certified(self) -> bool:
        """Every evaluation reached its natural-residual tolerance."""
        return all(e.converged for e in self.evaluations)

    def policy(self, x: ArrayLike) -> FloatArray:
        """Greedy action(s) in [-1, 1]^m for state(s) x (n,) or (N, n)."""
        return BoxQPPolicy(self.H, self.n_state)(x)


def policy_iteration(
    data: Transitions,
    config: PICEConfig,
    initial_policy: Policy | ArrayLike | None = None,
    solver: str | None = None,
) -> OfflineResult:
    """Algorithm 1 with a choice of evaluation solver ("lstsq" gives LSPI)."""
    data.check(config)
    if initial_policy is None:
        pol: Policy = zero_policy(config.n_action)
    elif callable(initial_policy):
        pol = initial_policy
    else:
        h0 = np.asarray(initial_policy, dtype=np.float64)
        if h0.shape != (config.k, config.k):
            raise TunerInputError(
                f"initial_policy: an array must be an H of shape ({config.k}, {config.k})"
            )
        pol = BoxQPPolicy(h0, config.n_state)
    r_prev: FloatArray | None = None
    evals: list[Evaluation] = []
    change = float("inf")
    h = np.zeros((config.k, config.k))
    const = 0.0
    for _ in range(config.max_policy_iterations):
        ev = evaluate(data, pol, config, r0=r_prev, solver=solver)
        evals.append(ev)
        h, const = ev.H, ev.constant
        pol = BoxQPPolicy(h, config.n_state)
        if r_prev is not None:
            change = float(np.linalg.norm(ev.r - r_prev))
            if change <= config.offline_tol:
                return OfflineResult(h, const, len(evals), True, change, config.n_state, evals)
        r_prev = ev.r
    return OfflineResult(h, const, len(evals), False, change, config.n_state, evals)


def train_offline(
    transitions: Transitions,
    config: PICEConfig | None = None,
    initial_policy: Policy | ArrayLike | None = None,
) -> OfflineResult:
    """Offline off-policy PICE on a fixed buffer (Algorithm 1).

    Args:
        transitions: the samples (any behaviour policy).
        config: settings; PICEConfig() by default.
        initial_policy: None (u = 0), a callable mapping (N, n) states to (N, m) actions, or
            an (n+m, n+m) H whose greedy policy starts the iteration.

    Returns:
        OfflineResult with the final H, the number of evaluations and their certificates.
    """
    return policy_iteration(transitions, config or PICEConfig(), initial_policy)


__all__ = [
    "SOLVERS",
    "OfflineResult",
    "PICEConfig",
    "Transitions",
    "TunerInputError",
    "evaluate",
    "n_basis",
    "on_ball_edge",
    "policy_iteration",
    "r_of",
    "train_offline",
    "zero_policy",
]
