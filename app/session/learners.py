"""Per-phase learners of a session: online PICE from a zero or pre-trained Q (the research
harness's variants, app.session.variant: LSPI, a random Q).

Each phase gets its own generator, seeded from (session seed, phase index), so a session is
reproducible bit for bit and a phase's exploration does not depend on the others'. A
pre-trained start reads the H of that phase from a stored offline policy (app.pretrain).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from app.errors import InvalidInputError
from app.session.phase_tuner import PhaseTuner
from app.session.specs import PhaseOptions, SessionSpec
from app.session.variant import PRODUCT, TuningVariant
from app.storage.store import Store
from plant.types import PHASES, ParamBounds
from tuner.harmonic import NOMINAL_WINDOW_FRAC
from tuner.online import OnlinePICE
from tuner.pice import PICEConfig
from tuner.state_registry import DEFAULT_STATE_KIND, state_kind

RANDOM_GAIN_STD = 0.5
"""Std of the entries of a random initial feedback gain (normalised units)."""


def config_for(opt: PhaseOptions, variant: TuningVariant = PRODUCT) -> PICEConfig:
    """PICE settings of a phase: from its state kind (tuner.statekind.StateKind.config),
    solver from the variant's algorithm, the timing error's scale (fraction of the cycle)
    from the variant's state scaling."""
    solver = "lstsq" if variant.algorithm == "lspi" else "newton"
    return state_kind(opt.features).config(solver, variant.duration_scale_frac)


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
    if entry.get("features", DEFAULT_STATE_KIND) != features:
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
    fraction of each parameter, StateKind.model_scale, with the sim's nominal window
    fractions where the kind weighs by them) on the phase's own block; every other entry 0.
    Phases whose kind has model_judges_pretrained only. None when no phase carries one (the
    model then starts on the session's own samples alone)."""
    rows = [t.kind.n_state for t in tuners]
    j0 = np.zeros((sum(rows), 3 * len(tuners)))
    span = bounds.arrays()[1] - bounds.arrays()[0]
    found = False
    for i, t in enumerate(tuners):
        opt = spec.phase(t.name)
        pretrained = opt.initial_policy == "pretrained" and opt.policy_id is not None
        if not (t.tune and pretrained and t.kind.model_judges_pretrained):
            continue
        assert opt.policy_id is not None
        pol = store.get_policy(opt.policy_id)
        b = ((pol["data"].get("phases") or {}).get(t.name) or {}).get("response")
        if b is None:
            continue
        s = t.scaling
        rows_per_x = t.kind.model_scale(s, t.tolerance, NOMINAL_WINDOW_FRAC[i])[:, None]
        resp = np.asarray(b, dtype=np.float64) * rows_per_x
        resp = resp * (span[i] / np.asarray(s.action))[None, :]
        r0 = sum(rows[:i])
        j0[r0 : r0 + rows[i], 3 * i : 3 * i + 3] = resp
        found = True
    return j0.tolist() if found else None


def phase_bounds(
    variant: TuningVariant, bounds: ParamBounds | None, i: int
) -> tuple[Any, Any] | None:
    """(lower, upper) of phase i when the variant scales actions to the plant's ranges."""
    if bounds is None or variant.action_scaling != "range":
        return None
    lo, hi = bounds.arrays()
    return lo[i], hi[i]


def make_learners(
    store: Store,
    spec: SessionSpec,
    bounds: ParamBounds | None = None,
    variant: TuningVariant = PRODUCT,
) -> list[PhaseTuner]:
    """Fresh phase tuners for a new session (learner per tuned phase); bounds are the
    plant's (used for range-scaled actions, TuningVariant.action_scaling); each learner
    carries its own exploration generator, seeded from the session seed and the phase index."""
    tuners = []
    for i, name in enumerate(PHASES):
        opt = spec.phase(name)
        learner = None
        if opt.tune:
            cfg = config_for(opt, variant)
            rng = np.random.default_rng([spec.seed, i])
            h: Any = None
            const = 0.0
            if opt.initial_policy == "pretrained":
                assert opt.policy_id is not None
                h, const = pretrained_h(store, opt.policy_id, name, opt.features)
                # No retried evaluations (tuner.pice.OnlineSolve.prox_growth): this Q
                # was fit offline on hundreds to thousands of samples; when a 15-sample
                # batch cannot be solved certified and off the ball edge, keeping it beats a
                # strongly anchored 15-sample update. A random or zero Q carries no
                # information, so there the retried update is kept; retrying here too
                # lowered leave-one-out success on the cohort (docs/research/tuning.md).
                # Harmonic phases do retry: without, far more of their online evaluations
                # were refused (docs/research/harmonic.md).
                if not state_kind(opt.features).retry_pretrained:
                    cfg = dataclasses.replace(
                        cfg, online=dataclasses.replace(cfg.online, prox_growth=1.0)
                    )
            elif name in variant.random_policy:
                h = random_h(np.random.default_rng([spec.seed, i, 1]), cfg.n_state, 3)
            learner = OnlinePICE(cfg, rng=rng, H=h, constant=const, allow_learning=opt.online)
        tuners.append(
            PhaseTuner.build(
                name, opt.tune, opt.features, learner, _scale(opt.action_scale),
                phase_bounds(variant, bounds, i), variant.duration_scale_frac,
            )
        )  # fmt: skip
    return tuners


def restore_learners(
    spec: SessionSpec,
    phases: dict[str, Any],
    bounds: ParamBounds | None = None,
    variant: TuningVariant = PRODUCT,
) -> list[PhaseTuner]:
    """Phase tuners rebuilt from a stored engine snapshot (crash resume)."""
    tuners = []
    for i, name in enumerate(PHASES):
        opt = spec.phase(name)
        d = phases[name]
        learner = None if d["learner"] is None else OnlinePICE.from_state_dict(d["learner"])
        t = PhaseTuner.build(
            name, opt.tune, opt.features, learner, _scale(opt.action_scale),
            phase_bounds(variant, bounds, i), variant.duration_scale_frac,
        )  # fmt: skip
        t.load_state(d)
        tuners.append(t)
    return tuners


def _scale(a: list[float] | None) -> tuple[float, float, float] | None:
    """The spec's action scale (three factors) as the tuner's tuple."""
    return None if a is None else (float(a[0]), float(a[1]), float(a[2]))
