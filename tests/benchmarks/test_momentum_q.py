"""Momentum Q-learning (benchmarks.research.momentum_q; Cetindag et al. 2024)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.research.momentum_q import MomentumQConfig, train_momentum_q
from tests.tuner.lq import LQ
from tuner.boxqp import BoxQPPolicy
from tuner.pice import Transitions, TunerInputError

SYS = LQ()


def test_momentum_q_learning_reduces_the_bellman_error_and_is_deterministic() -> None:
    data = SYS.off_policy(400, np.random.default_rng(1), x_range=0.5, u_range=0.8)
    cfg = MomentumQConfig(n_state=2, n_action=3, iterations=60)
    a = train_momentum_q(data, cfg)
    b = train_momentum_q(data, cfg)
    assert a.H.tobytes() == b.H.tobytes()
    assert np.mean(a.bellman_error[-5:]) < 0.2 * np.mean(a.bellman_error[:5])
    u = a.policy(np.array([0.3, -0.3]))
    assert u.shape == (3,) and np.all(np.abs(u) <= 1)


def test_momentum_q_targets_the_optimal_q_of_its_discount() -> None:
    sys7 = LQ(alpha=0.7)
    _, h_opt = sys7.optimal()
    data = sys7.off_policy(500, np.random.default_rng(2), x_range=0.5, u_range=0.8)
    res = train_momentum_q(data, MomentumQConfig(n_state=2, n_action=3, iterations=400))
    # A gradient method: close to, not exactly at, the optimal Q of gamma = 0.7.
    assert np.abs(res.H - h_opt).max() <= 0.1 * np.abs(h_opt).max()
    pol, opt = BoxQPPolicy(res.H, 2), BoxQPPolicy(h_opt, 2)
    x = np.random.default_rng(3).uniform(-0.3, 0.3, (20, 2))
    assert np.abs(pol(x) - opt(x)).max() < 0.2


def test_momentum_q_rejects_mismatched_data() -> None:
    x = np.zeros((4, 2))
    with pytest.raises(TunerInputError, match="MomentumQConfig"):
        train_momentum_q(Transitions(x, np.zeros((4, 3)), np.zeros(4), x), MomentumQConfig())
