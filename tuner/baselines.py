"""The LSPI baseline behind the PICE interfaces.

LSPI (Lagoudakis & Parr 2003): policy iteration whose evaluation is the unconstrained
LSTD-Q solution of A_hat r = b_hat (no PSD constraint). Its H may be indefinite; the
greedy policy is then the global minimiser over the box (tuner.boxqp, documented choice).
Online LSPI is OnlinePICE with PICEConfig(solver="lstsq"). The momentum Q-learning baseline
of the harmonic study is research: benchmarks/research/momentum_q.py.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from tuner.pice import OfflineResult, PICEConfig, Policy, Transitions, policy_iteration


def train_lspi(
    transitions: Transitions,
    config: PICEConfig | None = None,
    initial_policy: Policy | ArrayLike | None = None,
) -> OfflineResult:
    """Offline LSPI on a fixed buffer: same loop and stopping rule as train_offline."""
    return policy_iteration(transitions, config or PICEConfig(), initial_policy, solver="lstsq")
