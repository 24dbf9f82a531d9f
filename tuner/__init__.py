"""kneetune's pure tuning library: features, costs, PICE, baselines and stopping rules.

Everything here is deterministic given its inputs (randomness only through a numpy
Generator passed in) and imports only the standard library, numpy, scipy and cvxpy.

Modules: features (per-phase extrema, Fourier coefficients), harmonic (the harmonic state
in normative-SD units, its band cost and band rule), normative (Bovi 2011 curves and
targets), costs (scaling, stage cost), rules (target set, success, safety, early
stopping), quadratic (svec basis r <-> H), projection (PSD cone, ball, Dykstra), boxqp
(exact greedy policy over [-1, 1]^m), evaluation / vi / newton / projected (the PICE
variational inequality and its solvers), pice (PICEConfig, Transitions, offline
Algorithm 1), online (OnlinePICE, Algorithm 2), baselines (LSPI), symmetry (the sound
side's own cycles and the symmetry target).

`__all__` is the API the product (app/, server/, sim/) uses, with the errors it raises. The
solvers' internals are imported from their modules; the research variants (momentum
Q-learning, the whole-cycle harmonic state) live in benchmarks/research.

Example: offline PICE on a small linear system, then an online learner started from it.

>>> import numpy as np
>>> from tuner import Transitions, PICEConfig, train_offline, OnlinePICE
>>> rng = np.random.default_rng(0)
>>> a = np.array([[0.6, 0.2], [-0.1, 0.7]])
>>> b = np.array([[0.3, -0.2, 0.1], [0.1, 0.25, -0.15]])
>>> x = rng.uniform(-0.3, 0.3, (135, 2))
>>> u = rng.uniform(-0.5, 0.5, (135, 3))
>>> g = x[:, 0] ** 2 + 0.5 * x[:, 1] ** 2 + 0.01 * (u ** 2).sum(axis=1)
>>> result = train_offline(Transitions(x, u, g, x @ a.T + u @ b.T), PICEConfig())
>>> result.converged, result.H.shape
(True, (5, 5))
>>> bool(np.linalg.eigvalsh(result.H).min() >= -1e-12)
True
>>> action = result.policy(np.array([0.5, -0.2]))
>>> action.shape, bool(np.all(np.abs(action) <= 1.0))
((3,), True)
>>> learner = OnlinePICE(PICEConfig(), rng=np.random.default_rng(1), H=result.H)
>>> learner.observe(x[0], learner.act(x[0]), float(g[0]), x[1])
False
"""

from __future__ import annotations

from tuner.baselines import train_lspi
from tuner.costs import (
    CostWeights,
    PhaseScaling,
    action_to_delta,
    default_scaling,
    delta_to_action,
    normalised_state,
    stage_cost,
    tolerance_edge_cost,
)
from tuner.features import (
    PHASES,
    FeatureError,
    TimeFeatures,
    average_time_features,
    extract_time_features,
    resample_cycle,
)
from tuner.normative import (
    CITATION,
    CURVE_NAMES,
    NormativeCurve,
    UnknownCurveError,
    load_curve,
    target_time_features,
)
from tuner.online import OnlinePICE
from tuner.pice import OfflineResult, PICEConfig, Transitions, TunerInputError, train_offline
from tuner.quadratic import q_value
from tuner.rules import (
    TargetSet,
    early_stop,
    in_target,
    is_success,
    safety_violation,
)

__all__ = [
    "CITATION",
    "CURVE_NAMES",
    "PHASES",
    "CostWeights",
    "FeatureError",
    "NormativeCurve",
    "OfflineResult",
    "OnlinePICE",
    "PICEConfig",
    "PhaseScaling",
    "TargetSet",
    "TimeFeatures",
    "Transitions",
    "TunerInputError",
    "UnknownCurveError",
    "action_to_delta",
    "average_time_features",
    "default_scaling",
    "delta_to_action",
    "early_stop",
    "extract_time_features",
    "in_target",
    "is_success",
    "load_curve",
    "normalised_state",
    "q_value",
    "resample_cycle",
    "safety_violation",
    "stage_cost",
    "target_time_features",
    "tolerance_edge_cost",
    "train_lspi",
    "train_offline",
]
