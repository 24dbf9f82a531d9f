"""The LSPI baseline (unconstrained LSTD-Q)."""

from __future__ import annotations

import numpy as np

from tests.tuner.lq import LQ
from tuner.baselines import train_lspi
from tuner.pice import PICEConfig

SYS = LQ()


def test_lspi_reaches_the_optimum_on_noise_free_data() -> None:
    _, h_opt = SYS.optimal()
    res = train_lspi(SYS.off_policy(135, np.random.default_rng(0)), PICEConfig())
    assert res.converged
    assert all(e.solver == "lstsq" for e in res.evaluations)
    assert np.abs(res.H - h_opt).max() <= 1e-9 * np.abs(h_opt).max()


def test_lspi_policy_is_defined_for_an_indefinite_h() -> None:
    found_indefinite = False
    for seed in range(10):
        data = SYS.on_policy(np.zeros((3, 2)), 15, np.random.default_rng(seed), noise=0.1)
        res = train_lspi(data, PICEConfig(max_policy_iterations=3))
        if np.linalg.eigvalsh(res.H[2:, 2:]).min() < 0:
            found_indefinite = True
        u = res.policy(np.random.default_rng(seed).normal(size=(5, 2)))
        assert np.all(np.abs(u) <= 1.0) and np.all(np.isfinite(u))
    assert found_indefinite
