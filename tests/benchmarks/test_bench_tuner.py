"""The offline figures of benchmarks/bench_tuner.py: the lean reference is the same iteration."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from benchmarks.bench_tuner import OFFLINE_CONFIG, _off_policy, _optimal, lean_offline
from tuner import train_offline


def test_lean_reference_and_product_give_the_same_exact_q() -> None:
    _, h_opt = _optimal()
    for seed, noise in ((0, 0.0), (1, 0.0), (2, 0.02), (3, 0.02)):
        data = _off_policy(135, seed, noise)
        res = train_offline(data, OFFLINE_CONFIG)
        h_lean, evals = lean_offline(data, OFFLINE_CONFIG)
        assert res.converged and res.certified
        assert np.abs(h_lean - res.H).max() <= 1e-8 * np.abs(res.H).max()
        assert evals == res.iterations
        if noise == 0.0:  # exact on the LQ check (eval_tol 1e-10): the Riccati solution's Q
            exact = replace(OFFLINE_CONFIG, eval_tol=1e-10)
            for h in (train_offline(data, exact).H, lean_offline(data, exact)[0]):
                assert np.abs(h - h_opt).max() <= 1e-12 * np.abs(h_opt).max()
