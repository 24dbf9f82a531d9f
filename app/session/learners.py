"""Per-phase learners of a session: online PICE (or LSPI) from a zero, random or pre-trained Q.

Each phase gets its own generator, seeded from (session seed, phase index), so a session is
reproducible bit for bit and a phase's exploration does not depend on the others'. A
pre-trained start reads the H of that phase from a stored offline policy (app.pretrain).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from app.errors import InvalidInputError
from app.session.phase_tuner import N_HARMONICS, PhaseTuner, stage_weights
from app.session.specs import PhaseOptions, SessionSpec
from app.storage.store import Store
from plant.types import PHASES, ParamBounds
from tuner.costs import PhaseScaling, stage_floor, tolerance_edge_cost
from tuner.harmonic import BAND_EDGE_COST, state_dim
from tuner.online import OnlinePICE
from tuner.pice import PICEConfig
from tuner.quadratic import n_basis

RANDOM_GAIN_STD = 0.5
"""Std of the entries of a random initial feedback gain (normalised units)."""


HARMONIC_EXPLORATION_STD = 0.5
"""Exploration std of a harmonic phase (0.3 for time). Measured on the default patient: at
fixed parameters a window state's update-to-update std is 0.03-0.06 against a sensitivity of
0.1-0.2 per unit action (time state: 0.004-0.015 against 0.06-0.15), and the neighbouring
phases' actions move a window too; with 0.3 the swing learners often learned the wrong sign
(docs/harmonic.md)."""


def n_state(features: str) -> int:
    return 2 if features == "time" else state_dim(N_HARMONICS, tail=True)


FLOORED_FEATURES: tuple[str, ...] = ("time", "harmonic")
"""State kinds whose evaluations keep H above the stage cost's floor, H - blkdiag(Rs, Ra)
PSD (PICEConfig.q_floor, tuner.costs.stage_floor), instead of the paper's H PSD. Measured
on the 48-patient cohort (docs/tuning.md, fix 10): with H PSD the pre-trained Q's action
curvature fell to 0-0.001 (below Ra = 0.01), greedy gains reached 98 per unit state and the
leave-one-out arm's outcome changed with the BLAS kernel's rounding (29-38 % success, 6 of
48 trials alike on two kernels); with the floor, gains <= 12, 45 of 48 trials alike, and
leave-one-out success 44 % for both state kinds."""


def features_config(features: str, solver: str = "newton") -> PICEConfig:
    """PICE settings for a state kind. Time: the paper's (batch 15 = the 15 unknowns of a
    quadratic Q in 2 + 3 variables, early stop below 0.043). Harmonic (4 numbers per phase,
    tuner.harmonic): a batch of 28 = the unknowns of a quadratic Q in 4 + 3 variables, early
    stop below the band-edge cost 1.0 (the quantity of its success rule), exploration
    HARMONIC_EXPLORATION_STD. A kind in FLOORED_FEATURES evaluates over H >= blkdiag(Rs,
    Ra) of its stage cost."""
    n = n_state(features)
    floor = stage_floor(stage_weights(features)) if features in FLOORED_FEATURES else ()
    if features == "time":
        return PICEConfig(n_state=n, n_action=3, solver=solver, q_floor=floor)
    return PICEConfig(
        n_state=n,
        n_action=3,
        solver=solver,
        batch_size=n_basis(n + 3, False),
        early_stop_cost=BAND_EDGE_COST,
        exploration_std=HARMONIC_EXPLORATION_STD,
        q_floor=floor,
    )


def config_for(opt: PhaseOptions, duration_frac: float = 0.24) -> PICEConfig:
    """PICE settings of a phase: dimensions from its features, solver from its algorithm; for
    the time state, the early-stop cost of the target-set corner under the state scaling
    (0.043 with the paper's 0.24)."""
    cfg = features_config(opt.features, "lstsq" if opt.algorithm == "lspi" else "newton")
    if opt.features == "time" and duration_frac != 0.24:
        edge = tolerance_edge_cost(scaling=PhaseScaling(duration_frac=duration_frac))
        cfg = dataclasses.replace(cfg, early_stop_cost=round(edge, 4))
    return cfg


def random_h(rng: np.random.Generator, n: int, m: int) -> np.ndarray:
    """A random PSD Q matrix whose greedy policy is u = -K x with a random gain K (m, n).

    H = [[K'K + I, K'], [K, I]] is PSD (its Schur complement is I) and its unconstrained
    minimiser over u is -K x: a random but admissible (bounded, box-clipped) initial policy.
    """
    k = rng.normal(0.0, RANDOM_GAIN_STD, (m, n))
    return np.block([[k.T @ k + np.eye(n), k.T], [k, np.eye(m)]])


def pretrained_h(store: Store, policy_id: str, phase: str, features: str) -> tuple[Any, float]:
    """(H, constant) of one phase from a stored offline policy; typed errors when unusable."""
    pol = store.get_policy(policy_id)
    entry = (pol["data"].get("phases") or {}).get(phase)
    if entry is None:
        raise InvalidInputError(
            f"policy {policy_id!r} has no {phase} policy",
            field=f"phases.{phase}.policy_id",
            fix="pre-train with samples of this phase or choose another policy",
        )
    if entry.get("features", "time") != features:
        raise InvalidInputError(
            f"policy {policy_id!r} was trained on {entry.get('features')} features, not {features}",
            field=f"phases.{phase}.features",
            fix="use the policy's features",
        )
    return entry["H"], float(entry.get("constant", 0.0))


def model_prior(
    store: Store, spec: SessionSpec, tuners: list[PhaseTuner], bounds: ParamBounds
) -> list[list[float]] | None:
    """The session model's prior map (tuner.session_model): for each phase started from a
    pre-trained policy that stored its mean response to its own action (app.pretrain), that
    response in the model's units (the errors over the target's tolerances, per range
    fraction of each parameter) on the phase's own block; every other entry 0. Time-state
    phases only. None when no phase carries one (the model then starts on the session's own
    samples alone)."""
    rows = [2 if t.features == "time" else state_dim(N_HARMONICS, tail=True) for t in tuners]
    j0 = np.zeros((sum(rows), 3 * len(tuners)))
    span = bounds.arrays()[1] - bounds.arrays()[0]
    found = False
    for i, t in enumerate(tuners):
        opt = spec.phase(t.name)
        pretrained = opt.initial_policy == "pretrained" and opt.policy_id is not None
        # time state only: on the harmonic state it measured worse (docs/tuning.md)
        if not (t.tune and pretrained and t.features == "time"):
            continue
        assert opt.policy_id is not None
        pol = store.get_policy(opt.policy_id)
        b = ((pol["data"].get("phases") or {}).get(t.name) or {}).get("response")
        if b is None:
            continue
        s, tol = t.scaling, t.tolerance
        rows_per_x = np.array([[s.peak_deg / tol.peak_deg], [s.duration_frac / tol.duration_frac]])
        resp = np.asarray(b, dtype=np.float64) * rows_per_x
        resp = resp * (span[i] / np.asarray(s.action))[None, :]
        r0 = sum(rows[:i])
        j0[r0 : r0 + rows[i], 3 * i : 3 * i + 3] = resp
        found = True
    return j0.tolist() if found else None


def phase_bounds(spec: SessionSpec, bounds: ParamBounds | None, i: int) -> tuple[Any, Any] | None:
    """(lower, upper) of phase i when the spec scales actions to the plant's ranges."""
    if bounds is None or spec.action_scaling != "range":
        return None
    lo, hi = bounds.arrays()
    return lo[i], hi[i]


def make_learners(
    store: Store, spec: SessionSpec, bounds: ParamBounds | None = None
) -> list[PhaseTuner]:
    """Fresh phase tuners for a new session (learner per tuned phase); bounds are the
    plant's (used for range-scaled actions, SessionSpec.action_scaling); each learner carries
    its own exploration generator, seeded from the session seed and the phase index."""
    tuners = []
    for i, name in enumerate(PHASES):
        opt = spec.phase(name)
        learner = None
        if opt.tune:
            cfg = config_for(opt, spec.duration_scale_frac)
            rng = np.random.default_rng([spec.seed, i])
            h: Any = None
            const = 0.0
            if opt.initial_policy == "random":
                h = random_h(np.random.default_rng([spec.seed, i, 1]), cfg.n_state, 3)
            elif opt.initial_policy == "pretrained":
                assert opt.policy_id is not None
                h, const = pretrained_h(store, opt.policy_id, name, opt.features)
                # No retried evaluations (tuner.pice.PICEConfig.online_prox_growth): this Q
                # was fit offline on hundreds to thousands of samples; when a 15-sample
                # batch cannot be solved certified and off the ball edge, keeping it beats a
                # strongly anchored 15-sample update. A random or zero Q carries no
                # information, so there the retried update is kept. On 48 patients (seed 0)
                # retries everywhere gave leave-one-out 50.0 % success, this 56.2 %
                # (docs/tuning.md). Harmonic phases do retry: without, 6.8 of their online
                # evaluations per leave-one-out session were refused and 13 of 48 succeeded;
                # with, 2.2 and 15 of 48 (docs/harmonic.md).
                if opt.features != "harmonic":
                    cfg = dataclasses.replace(cfg, online_prox_growth=1.0)
            learner = OnlinePICE(cfg, rng=rng, H=h, constant=const, allow_learning=opt.online)
        tuners.append(
            PhaseTuner.build(
                name, opt.tune, opt.features, learner, _scale(opt.action_scale),
                phase_bounds(spec, bounds, i), spec.duration_scale_frac,
            )
        )  # fmt: skip
    return tuners


def restore_learners(
    spec: SessionSpec, phases: dict[str, Any], bounds: ParamBounds | None = None
) -> list[PhaseTuner]:
    """Phase tuners rebuilt from a stored engine snapshot (crash resume)."""
    tuners = []
    for i, name in enumerate(PHASES):
        opt = spec.phase(name)
        d = phases[name]
        learner = None if d["learner"] is None else OnlinePICE.from_state_dict(d["learner"])
        t = PhaseTuner.build(
            name, opt.tune, opt.features, learner, _scale(opt.action_scale),
            phase_bounds(spec, bounds, i), spec.duration_scale_frac,
        )  # fmt: skip
        t.load_state(d)
        tuners.append(t)
    return tuners


def _scale(a: list[float] | None) -> tuple[float, float, float] | None:
    """The spec's action scale (three factors) as the tuner's tuple."""
    return None if a is None else (float(a[0]), float(a[1]), float(a[2]))
