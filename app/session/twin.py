"""A virtual twin warm start: tune a simulated copy of the patient before the patient walks.

The twin is a sim walker (sim.patients.Patient) built from what the clinician entered in the
patient record only: body mass, height, prosthetic side and cadence (app.session.simbody
BODY_FIELDS). Everything the record cannot say (posture and hip strategy, socket alignment,
foot stiffness, intact knee and ankle, prosthesis mass, stride variability) takes the centre
of the documented population's range (sim.patients.POPULATION), since the twin knows nothing
better about this person; a record field left empty takes the population centre as well.
An ensemble adds variants of the twin whose unrecorded fields are drawn from the population
(twin_members); a set's score is then the mean over the twins, so that it does not hang on
the centre being right.

tune_twin searches the 12 impedance parameters on the twin with CMA-ES (the `cma` package):
the parameters as fractions [0, 1] of the plant's bounds (so no candidate leaves the bounds),
each evaluation applies a set and walks 1 + EVAL_CYCLES cycles on one continuous plant per
twin, the first discarded, and scores the session's own observation of those cycles (the session's
target curve and timing normalisation, app.session.observe): the summed squared excess of
every phase's peak and timing errors over a margin inside the target set (MARGIN: 1.0 deg,
2 % of the cycle, against the target set's 1.5 deg and 3 %), in target-set units, so the
twin aims at the middle of the target set and leaves room for the person's differences. A
fall, or cycles without an observation, score FALL_SCORE. The search starts from the
session's initial impedance (sigma SIGMA0 of each range, population POPSIZE) and stops at
score 0 or after the evaluation budget. Deterministic given the seed.

The result goes through the same gate as any initial impedance before a session may use it
(TwinResult.accepted): inside the plant's bounds, walked by every twin without a fall and
with every phase's peak within the session's safety bound, and better than the start (or
the start already at score 0); otherwise the session keeps its own initial impedance and
says why. pretrain_on_twins then runs PRETRAIN_SESSIONS_PER_TWIN sessions per twin from sets
around the twin's and trains offline PICE policies on their samples (docs/dev/app.md, "Virtual
twin warm start"); SessionManager writes both into the session's stored spec.

The sets the search walked also give the twins' linear map of every phase's errors over the
12 parameters around the twin's set (fit_twin_map); it is stored with the twin policy, and a
session started from that policy gives it to the session model as its prior (twin_prior),
so that the model knows how the phases couple from the first update on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Final

import numpy as np

from app.session.simbody import BODY_FIELDS
from app.session.variant import TuningVariant
from plant.types import ImpedanceParams, ParamBounds

HIDDEN_FIELDS: Final[tuple[str, ...]] = (
    "variability",
    "hip_offset_deg",
    "hip_scale",
    "knee_scale",
    "ankle_offset_deg",
    "prosthesis_mass_scale",
    "foot_stiffness_scale",
    "socket_flexion_deg",
    "p_hip_swing_flexion_deg",
)
"""Walker fields no patient record holds: the twin takes the centre of their population range."""
EVAL_CYCLES: Final[int] = 4
"""Cycles scored per evaluation (after one discarded settling cycle)."""
MARGIN: Final[tuple[float, float]] = (1.0, 0.02)
"""Peak (deg) and timing (cycle fraction) errors below which a phase scores 0."""
TARGET_SET: Final[tuple[float, float]] = (1.5, 0.03)
"""The sessions' target set: |peak error| <= 1.5 deg, |timing error| <= 3 % of the cycle."""
FALL_SCORE: Final[float] = 100.0
POPSIZE: Final[int] = 12
SIGMA0: Final[float] = 0.2
"""Initial CMA-ES step, as a fraction of every parameter's range."""
MAP_BANDWIDTH: Final[float] = 0.3
"""Distance (Euclidean, over the 12 range fractions) at which a walked set weighs exp(-1/2)
in the twin's linear map around its best set (fit_twin_map)."""
MAP_RIDGE: Final[float] = 1e-5
"""Ridge weight toward 0 on the twin map's slopes, per unit of sample weight (squared range
fractions): keeps a direction the search never varied finite."""
MAP_MIN_SETS: Final[int] = 26
"""No twin map from fewer sets walked than this (twice the 13 coefficients per error)."""
MODEL_MIN_SAMPLES: Final[int] = 1
"""With the twin's map as its prior, the session model fits (and steps) from this many of the
session's own updates (tuner.session_model.ModelConfig.prior_min_samples)."""
TWIN_SEED: Final[int] = 17
"""Stride-to-stride seed of the twin walker (its randomness is its own, not the patient's)."""


def twin_patient(patient: dict[str, Any]) -> Any:
    """The twin walker (sim.patients.Patient named "twin") of a patient record: the record's
    BODY_FIELDS where given, the population centre for every other field. PatientError
    (naming the field) when a record value is outside what the sim walks."""
    from sim.patients import POPULATION, Patient

    centre = {k: round((POPULATION[k].lo + POPULATION[k].hi) / 2.0, 3) for k in POPULATION}
    body: dict[str, Any] = {k: centre[k] for k in BODY_FIELDS if k in centre}
    body.update({k: patient[k] for k in BODY_FIELDS if patient.get(k) is not None})
    if "side" not in body:
        body["side"] = "right"
    fields: dict[str, Any] = {**body, **{k: centre[k] for k in HIDDEN_FIELDS}}
    return Patient(name="twin", seed=TWIN_SEED, **fields)


@dataclass
class TwinProgress:
    """Where a twin search is: evaluations done of the budget, best score so far (0 = every
    phase inside the margin)."""

    evaluations: int
    budget: int
    best_score: float
    stage: str = "search"
    """search (the CMA-ES search), then pretrain (twin sessions for the policy)."""


@dataclass
class TwinResult:
    """What a twin search found.

    params: the best set (phase -> {"K" Nm/deg, "theta_e" deg, "C" Nm s/deg}).
    score: its score (0 = every phase inside the margin on the twin).
    start_score: the score of the start set on the twin.
    errors: per phase [peak error deg, timing error % of the cycle] of the best set on the
        twin (None when it gave no observation).
    accepted: True when the set passed the gate (module docstring); reason says why not.
    """

    params: dict[str, dict[str, float]]
    score: float
    start_score: float
    evaluations: int
    budget: int
    errors: dict[str, list[float]] | None
    accepted: bool
    reason: str = ""
    twin: dict[str, Any] = field(default_factory=dict)
    policy: dict[str, Any] = field(default_factory=dict)
    """Per phase the offline PICE policy trained on the twin sessions' samples
    (app.pretrain.train_phases entries; empty without pre-training)."""
    policy_refused: dict[str, str] = field(default_factory=dict)
    model_map: list[list[float]] | None = None
    """(8, 12) the twins' linear map around the best set (fit_twin_map): rows per phase the
    peak error (deg) and timing error (cycle fraction), columns the 12 parameters as
    fractions of their ranges; None with too few sets walked near it."""

    def to_json(self) -> dict[str, Any]:
        return {
            "params": self.params,
            "score": round(self.score, 4),
            "start_score": round(self.start_score, 4),
            "evaluations": self.evaluations,
            "budget": self.budget,
            "errors": self.errors,
            "accepted": self.accepted,
            "reason": self.reason,
            "twin": self.twin,
            "policy_phases": sorted(self.policy),
            "policy_refused": self.policy_refused,
            "model_map": self.model_map,
        }


class _TwinEvaluator:
    """Score of one parameter set on the twins (see the module docstring): the mean of the
    members' scores. Keeps, per set walked, the first member's errors and the largest
    absolute peak error (deg) over all members (None after any fall)."""

    def __init__(
        self, twins: list[Any], bounds: ParamBounds, target_curve: str, timing: str, mode: str
    ) -> None:
        from app.session.observe import Targets
        from sim.plant import SimPlant
        from tuner.normative import load_curve

        self.lo, self.hi = (a.ravel() for a in bounds.arrays())
        self.plants = [SimPlant(t, mode=mode, seed=TWIN_SEED) for t in twins]
        self.targets = Targets.of(load_curve(target_curve))
        self.timing = timing
        self.n = 0
        self.seen: dict[bytes, tuple[tuple[np.ndarray, np.ndarray], float] | None] = {}
        self.walked: list[tuple[np.ndarray, np.ndarray]] = []
        """Every set walked without a fall: (v (12,) range fractions, the twins' mean errors
        (8,): per phase peak error deg then timing error cycle fraction)."""

    def params_of(self, v: np.ndarray) -> np.ndarray:
        """Parameters (4, 3) in their units, rounded as a session stores them."""
        p = np.clip(self.lo + np.asarray(v) * (self.hi - self.lo), self.lo, self.hi)
        return np.asarray(p.reshape(4, 3).round(4))

    def v_of(self, params: np.ndarray) -> np.ndarray:
        return np.asarray((np.asarray(params).ravel() - self.lo) / (self.hi - self.lo))

    def _errors(self, plant: Any) -> tuple[np.ndarray, np.ndarray] | None:
        from app.session.observe import observe
        from plant.types import PlantFaultError

        falls = plant.falls
        try:
            cs = plant.walk(1 + EVAL_CYCLES)[1:]
        except PlantFaultError:  # fell
            return None
        obs = observe([c for c in cs if c.ok] or cs, self.targets, timing=self.timing)
        if obs is None or plant.falls > falls:
            return None
        return np.asarray(obs.peak_error_deg), np.asarray(obs.time_error_frac)

    def __call__(self, v: np.ndarray) -> float:
        self.n += 1
        p = self.params_of(v)
        scores, first, worst, errs = [], None, 0.0, []
        for plant in self.plants:
            plant.apply(ImpedanceParams.from_array(p))
            e = self._errors(plant)
            if e is None:
                self.seen[p.tobytes()] = None
                return FALL_SCORE
            first = e if first is None else first
            errs.append(np.column_stack(e).ravel())
            worst = max(worst, float(np.max(np.abs(e[0]))))
            pe = np.maximum(np.abs(e[0]) - MARGIN[0], 0.0) / TARGET_SET[0]
            te = np.maximum(np.abs(e[1]) - MARGIN[1], 0.0) / TARGET_SET[1]
            scores.append(float(np.sum(pe**2 + te**2)))
        assert first is not None
        self.seen[p.tobytes()] = (first, worst)
        self.walked.append((self.v_of(p), np.mean(errs, axis=0)))
        return float(np.mean(scores))


def twin_members(patient: dict[str, Any], ensemble: int) -> list[Any]:
    """The twin (population centre) and ensemble - 1 variants of it whose hidden fields are
    drawn from the population (np.random.default_rng([TWIN_SEED, k])), the same for every
    patient: a set good for all of them does not hang on the centre being right."""
    from dataclasses import replace

    from sim.patients import POPULATION

    centre = twin_patient(patient)
    out = [centre]
    for k in range(1, ensemble):
        rng = np.random.default_rng([TWIN_SEED, k])
        hidden = {
            f: round(float(rng.uniform(POPULATION[f].lo, POPULATION[f].hi)), 3)
            for f in HIDDEN_FIELDS
        }
        out.append(replace(centre, name=f"twin_{k}", seed=TWIN_SEED + k, **hidden))
    return out


def tune_twin(
    patient: dict[str, Any],
    initial: ImpedanceParams,
    bounds: ParamBounds,
    *,
    budget: int,
    seed: int,
    safety_bound_deg: float,
    target_curve: str = "adult_natural",
    timing: str = "stance_swing",
    mode: str = "level",
    ensemble: int = 1,
    on_progress: Callable[[TwinProgress], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TwinResult:
    """Tune the twin of the patient record from `initial` with at most `budget` evaluations
    (module docstring); on_progress is called after every CMA-ES generation, should_stop
    (checked between generations) ends the search early with the best set so far."""
    import cma

    from plant.types import PHASES

    if budget < POPSIZE + 1:
        raise ValueError(f"twin budget {budget}: use at least {POPSIZE + 1} evaluations")
    twins = twin_members(patient, ensemble)
    twin = twins[0]
    f = _TwinEvaluator(twins, bounds, target_curve, timing, mode)
    v0 = np.clip(f.v_of(initial.to_array()), 0.0, 1.0)
    start = best = f(v0)
    best_v = v0
    opts = {"bounds": [0.0, 1.0], "popsize": POPSIZE, "maxfevals": budget, "seed": seed + 1,
            "ftarget": 0.0, "verbose": -9, "tolfun": 1e-6}  # fmt: skip
    es = cma.CMAEvolutionStrategy(v0, SIGMA0, opts)
    while best > 0.0 and not es.stop() and f.n + POPSIZE <= budget:
        if should_stop is not None and should_stop():
            break
        xs = es.ask()
        ys = [f(np.asarray(x)) for x in xs]
        es.tell(xs, ys)
        i = int(np.argmin(ys))
        if ys[i] < best:
            best, best_v = float(ys[i]), np.asarray(xs[i], dtype=np.float64)
        if on_progress is not None:
            on_progress(TwinProgress(f.n, budget, best))
    p = f.params_of(best_v)
    seen = f.seen.get(p.tobytes())
    e = None if seen is None else seen[0]
    errors = (
        None
        if e is None
        else {
            ph: [round(float(e[0][i]), 2), round(100.0 * float(e[1][i]), 2)]
            for i, ph in enumerate(PHASES)
        }
    )
    params = ImpedanceParams.from_array(p)
    jac = fit_twin_map(f.walked, f.v_of(p))
    worst = None if seen is None else seen[1]
    # a start already inside the margin on every twin is as good as the search gets
    accepted, reason = _gate(params, bounds, worst, safety_bound_deg, best < start or best <= 0)
    return TwinResult(
        params=params.to_mapping(),
        score=best,
        start_score=start,
        evaluations=f.n,
        budget=budget,
        errors=errors,
        accepted=accepted,
        reason=reason,
        twin={k: getattr(twin, k) for k in (*BODY_FIELDS, *HIDDEN_FIELDS)},
        model_map=None if jac is None else np.round(jac, 6).tolist(),
    )


def fit_twin_map(walked: list[tuple[np.ndarray, np.ndarray]], v0: np.ndarray) -> np.ndarray | None:
    """J (n_y, 12): the slopes of e ~ a + J (v - v0) over the sets the search walked (v range
    fractions, e the twins' mean errors), by least squares weighted by exp(-|v - v0|^2 /
    (2 MAP_BANDWIDTH^2)) with a ridge of MAP_RIDGE per unit weight on J; None when the
    search walked fewer than MAP_MIN_SETS sets without a fall. The session's errors are
    taken to move with the parameters as the twins' do near the twins' best set, while the
    errors themselves (the intercept) are measured on the person (the session model's fit)."""
    if len(walked) < MAP_MIN_SETS:
        return None
    d = np.asarray([v for v, _ in walked]) - np.asarray(v0)[None, :]
    e = np.asarray([y for _, y in walked])
    w = np.exp(-0.5 * np.sum(d**2, axis=1) / MAP_BANDWIDTH**2)
    x = np.hstack([np.ones((d.shape[0], 1)), d])
    xw = x * w[:, None]
    reg = np.diag(np.r_[0.0, np.full(d.shape[1], MAP_RIDGE * float(w.sum()))])
    coef = np.linalg.solve(xw.T @ x + reg, xw.T @ e)
    return np.asarray(coef[1:].T, dtype=np.float64)


def twin_prior(store: Any, spec: Any, tuners: list[Any]) -> list[list[float]] | None:
    """The session model's prior from the twin's map (fit_twin_map), in the model's units
    (each row over its phase's tolerance): when every phase has a (peak, timing) state and a
    tuned phase starts from a twin policy (app.session.manager stores the map with it). None
    otherwise (app.session.learners.model_prior then gives the per-phase population prior)."""
    if not tuners or not all(t.kind.peak_timing for t in tuners):
        return None
    for t in tuners:
        opt = spec.phase(t.name)
        if not (t.tune and opt.initial_policy == "pretrained" and opt.policy_id is not None):
            continue
        jac = store.get_policy(opt.policy_id)["data"].get("model_map")
        if jac is None:
            continue
        jac = np.asarray(jac, dtype=np.float64)
        tol = np.ravel([[u.tolerance.peak_deg, u.tolerance.duration_frac] for u in tuners])
        if jac.shape != (tol.size, 3 * len(tuners)):
            return None
        return np.asarray(jac / tol[:, None]).tolist()
    return None


def _gate(
    params: ImpedanceParams,
    bounds: ParamBounds,
    worst_peak_deg: float | None,
    safety_bound_deg: float,
    improved: bool,
) -> tuple[bool, str]:
    """(accepted, reason): the twin's set may start the session (module docstring);
    worst_peak_deg is the largest absolute peak error over the twins, None after a fall."""
    bad = bounds.violations(params)
    if bad:
        return False, "outside the plant's bounds: " + "; ".join(bad)
    if worst_peak_deg is None:
        return False, "a twin fell or gave no usable cycle with this set"
    worst = worst_peak_deg
    if worst > safety_bound_deg:
        return False, f"a peak error of {worst:.1f} deg on the twin exceeds the safety bound"
    if not improved:
        return False, "the twin found nothing better than the session's initial impedance"
    return True, ""


@dataclass
class _Job:
    thread: Any
    stop: Any
    progress: TwinProgress


class TwinJobs:
    """The twin searches this process runs, one background thread per session (the server's
    event loop never waits on one). start() launches a search; on_done receives its result
    (or the error text) in that thread once it ends; progress() reads where it is."""

    def __init__(self) -> None:
        import threading

        self._lock = threading.Lock()
        self._jobs: dict[str, _Job] = {}

    def start(
        self,
        sid: str,
        run: Callable[[Callable[[TwinProgress], None], Callable[[], bool]], TwinResult],
        on_progress: Callable[[TwinProgress], None],
        on_done: Callable[[TwinResult | None, str], None],
        budget: int,
    ) -> None:
        """Run run(progress, should_stop) in a thread named twin-<sid>."""
        import threading

        stop = threading.Event()

        def progress(p: TwinProgress) -> None:
            with self._lock:
                job = self._jobs.get(sid)
                if job is not None:
                    job.progress = p
            on_progress(p)

        def body() -> None:
            try:
                res: TwinResult | None = run(progress, stop.is_set)
                err = ""
            except Exception as e:  # reported to the clinician; the session keeps its start
                res, err = None, f"{type(e).__name__}: {e}"
            try:
                on_done(res, err)
            finally:
                with self._lock:
                    self._jobs.pop(sid, None)

        t = threading.Thread(target=body, name=f"twin-{sid[:8]}", daemon=True)
        with self._lock:
            self._jobs[sid] = _Job(t, stop, TwinProgress(0, budget, float("inf")))
        t.start()

    def progress(self, sid: str) -> TwinProgress | None:
        """Where the running search of sid is; None when none runs."""
        with self._lock:
            job = self._jobs.get(sid)
            return None if job is None else job.progress

    def join(self, sid: str, timeout_s: float | None) -> None:
        with self._lock:
            job = self._jobs.get(sid)
        if job is not None:
            job.thread.join(timeout_s)

    def stop_all(self, timeout_s: float) -> None:
        """Ask every search to end (it returns its best so far) and wait for them."""
        with self._lock:
            jobs = list(self._jobs.values())
        for j in jobs:
            j.stop.set()
        for j in jobs:
            j.thread.join(timeout_s)


PRETRAIN_UPDATES: Final[int] = 135
"""Update limit of each twin session whose samples train the twin policy."""
PRETRAIN_SESSIONS_PER_TWIN: Final[int] = 2
"""Twin sessions per twin of the ensemble (each from its own start set)."""
PRETRAIN_SPREAD: Final[float] = 0.25
"""Half-width of the start sets of the twin sessions around the twin's set, as a fraction of
each parameter's range (the random initial impedance of the cohort protocol)."""


def pretrain_on_twins(
    patient: dict[str, Any],
    spec: Any,
    variant: TuningVariant,
    start: ImpedanceParams,
    bounds: ParamBounds,
    *,
    ensemble: int,
    seed: int,
    manager_cls: Callable[..., Any],
    on_progress: Callable[[TwinProgress], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """Offline PICE policies from sessions on the twins: PRETRAIN_SESSIONS_PER_TWIN
    sessions per twin (a random
    initial policy, at most PRETRAIN_UPDATES updates, the spec's phase options, the session's
    tuning variant) from a set drawn within PRETRAIN_SPREAD of `start` in a temporary store, then
    app.pretrain.train_phases on every tuned phase's samples. Returns (phases, refused) as
    train_phases does. manager_cls is app.session.manager.SessionManager (passed in: the
    manager imports this module). Deterministic given the seed."""
    import tempfile
    from pathlib import Path

    from app.bus import Bus
    from app.pretrain import Selection, train_phases, transitions
    from app.storage.store import Store
    from sim.plant import SimPlant

    twins = twin_members(patient, ensemble)
    lo, hi = bounds.arrays()
    rng = np.random.default_rng([seed, TWIN_SEED, 3])
    walking: dict[str, Any] = {}

    def factory(plant: Any, record: Any, mode: str, seed_: int, sid: str) -> Any:
        return SimPlant(walking["twin"], mode=mode, seed=seed_)

    phases_opts = {
        p: {**spec.phase(p).model_dump(), "initial_policy": "zero", "policy_id": None}
        for p in spec.tuned_phases()
    }
    sampling = replace(variant, random_policy=tuple(spec.tuned_phases()))
    with tempfile.TemporaryDirectory(prefix="kneetune-twin-") as d:
        store = Store(Path(d) / "twin.db")
        m = manager_cls(store, Bus(history=10), plant_factory=factory,
                        plant_bounds=lambda _plant: bounds)  # fmt: skip
        try:
            pid = store.create_patient({"name": "virtual twin"})["id"]
            sids = []
            runs = [t for t in twins for _ in range(PRETRAIN_SESSIONS_PER_TWIN)]
            for k, t in enumerate(runs):
                if should_stop is not None and should_stop():
                    break
                walking["twin"] = t
                u = rng.uniform(-1.0, 1.0, lo.shape) * PRETRAIN_SPREAD * (hi - lo)
                init = np.asarray(np.round(np.clip(start.to_array() + u, lo, hi), 4), np.float64)
                s = m.create(
                    {
                        "patient_id": pid,
                        "plant": {"kind": "sim", "preset": "default", "pace": None,
                                  "use_patient_body": False},
                        "mode": spec.mode, "target_curve": spec.target_curve,
                        "initial_params": ImpedanceParams.from_array(init).to_mapping(),
                        "phases": phases_opts,
                        "max_updates": PRETRAIN_UPDATES, "seed": seed + k,
                        "cycles_per_update": spec.cycles_per_update,
                        "safety_bound_deg": spec.safety_bound_deg,
                    },
                    "twin",
                    sampling,
                )  # fmt: skip
                m.start(s["id"], "twin")
                m.wait(s["id"])
                sids.append(s["id"])
                if on_progress is not None:
                    on_progress(TwinProgress(k + 1, len(runs), float("nan"), "pretrain"))
            out: dict[str, Any] = {}
            refused: dict[str, str] = {}
            for p in spec.tuned_phases():
                opt = spec.phase(p)
                sel = Selection(session_ids=sids, mode=spec.mode, phases=[p],
                                features=opt.features, name="virtual twin")  # fmt: skip
                data = transitions(store, sel, p)
                if data is None:
                    refused[p] = "too few samples on the twins"
                    continue
                ph, rf = train_phases({p: data}, opt.features, variant.algorithm)
                out.update(ph)
                refused.update(rf)
            return out, refused
        finally:
            m.shutdown()
            store.close()
