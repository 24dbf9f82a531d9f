"""Momentum Q-learning (Cetindag et al. 2024, eqs. 15-16), the harmonic study's baseline.

Gradient steps on the sampled Bellman error with the greedy target min over the box, step
eta, momentum mu, discount gamma, batches of 100. The gradient is averaged over the batch
(the paper sums; with its eta = 0.7 a sum over 100 samples diverges), and the momentum term
is the heavy-ball +mu (r_i - r_(i-1)) (the printed minus sign would damp, not accelerate).
Research only (benchmarks/bench_harmonic.py, docs/research/harmonic.md): no product learner uses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tuner.boxqp import BoxQPPolicy
from tuner.pice import Transitions, TunerInputError
from tuner.quadratic import n_basis, quad_features, split_r

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MomentumQConfig:
    """Settings of momentum Q-learning (defaults of Cetindag et al. 2024, Table I).

    Attributes:
        n_state: state dimension (13 for N = 6 harmonics).
        n_action: action dimension.
        eta: learning rate.
        mu: momentum factor.
        gamma: discount factor.
        batch_size: samples per gradient step.
        iterations: number of gradient steps.
        constant_feature: add a constant basis function.
    """

    n_state: int = 13
    n_action: int = 3
    eta: float = 0.7
    mu: float = 0.9
    gamma: float = 0.7
    batch_size: int = 100
    iterations: int = 40
    constant_feature: bool = False

    def __post_init__(self) -> None:
        if not (self.eta > 0 and 0 <= self.mu < 1 and 0 <= self.gamma < 1):
            raise TunerInputError("MomentumQConfig: need eta > 0, 0 <= mu < 1, 0 <= gamma < 1")
        if self.batch_size < 1 or self.iterations < 1:
            raise TunerInputError("MomentumQConfig: batch_size and iterations must be >= 1")


@dataclass
class MomentumQResult:
    """Outcome of momentum Q-learning: final Q and the mean Bellman error per step."""

    H: FloatArray
    constant: float
    iterations: int
    n_state: int
    bellman_error: list[float] = field(default_factory=list)

    def policy(self, x: ArrayLike) -> FloatArray:
        """Greedy action(s) in [-1, 1]^m."""
        return BoxQPPolicy(self.H, self.n_state)(x)


def momentum_q_step(
    r: FloatArray, r_prev: FloatArray, batch: Transitions, config: MomentumQConfig
) -> tuple[FloatArray, float]:
    """One update of eq. 16 on a batch; returns (new r, mean squared Bellman error)."""
    k = config.n_state + config.n_action
    h, _ = split_r(r, k, config.constant_feature)
    pol = BoxQPPolicy(h, config.n_state)
    u_next = pol(batch.x_next)
    phi = quad_features(np.concatenate([batch.x, batch.u], axis=1), config.constant_feature)
    phi_n = quad_features(np.concatenate([batch.x_next, u_next], axis=1), config.constant_feature)
    delta = phi @ r - batch.g - config.gamma * (phi_n @ r)
    grad = phi.T @ delta / len(batch)
    return r - config.eta * grad + config.mu * (r - r_prev), float(np.mean(delta**2))


def train_momentum_q(
    transitions: Transitions, config: MomentumQConfig | None = None, r0: ArrayLike | None = None
) -> MomentumQResult:
    """Momentum Q-learning over consecutive batches of the buffer (cycling through it)."""
    cfg = config or MomentumQConfig()
    if transitions.x.shape[1] != cfg.n_state or transitions.u.shape[1] != cfg.n_action:
        raise TunerInputError(
            f"Transitions (n={transitions.x.shape[1]}, m={transitions.u.shape[1]}) do not "
            f"match MomentumQConfig (n_state={cfg.n_state}, n_action={cfg.n_action})"
        )
    k = cfg.n_state + cfg.n_action
    d = n_basis(k, cfg.constant_feature)
    r = np.zeros(d) if r0 is None else np.array(r0, dtype=np.float64)
    r_prev = r.copy()
    n = len(transitions)
    errors: list[float] = []
    for i in range(cfg.iterations):
        idx = (np.arange(cfg.batch_size) + i * cfg.batch_size) % n
        batch = Transitions(
            transitions.x[idx], transitions.u[idx], transitions.g[idx], transitions.x_next[idx]
        )
        r_new, err = momentum_q_step(r, r_prev, batch, cfg)
        r_prev, r = r, r_new
        errors.append(err)
    h, c = split_r(r, k, cfg.constant_feature)
    return MomentumQResult(h, c, cfg.iterations, cfg.n_state, errors)
