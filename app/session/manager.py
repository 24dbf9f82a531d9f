"""SessionManager: create, run and steer tuning sessions, each in its own worker thread.

Sessions run concurrently (one thread per running session, so sim work never blocks the
server's event loop). The engine (app.session.engine) is the single writer of a running session's
state; the manager writes only creation, the emergency stop (at once: the plant gets the
latched stop from the caller's thread, the worker only stands down), its release and the
interrupted mark of sessions that a previous process left running. A session cut short by a
crash or shutdown is resumed from the engine snapshot stored with its last committed update.

A latched plant (session state `estopped`) is kept open here until a clinician releases it
(release_estop): a device whose e-stop is not yet confirmed keeps reconnecting so that the
stop is re-sent first, and the release needs the plant.
"""

from __future__ import annotations

import builtins
import hmac
import logging
import math
import os
import secrets
import socket
import threading
import time
from collections import Counter
from typing import Any

from app.bus import Bus
from app.clinic import deploy
from app.clinic.knee import LASTS, knee_record
from app.errors import ConflictError, InvalidInputError
from app.paramtext import params_text
from app.session import records
from app.session.approvals import ApprovalControls, estopped_first
from app.session.control import Control
from app.session.engine import SessionEngine
from app.session.journal import Journal
from app.session.learners import pretrained_h
from app.session.plants import PlantBounds, PlantFactory, PlantSpec, bounds_for, make_plant
from app.session.proposal import proposal_view
from app.session.simbody import with_patient_body
from app.session.specs import (
    DevicePlantSpec,
    SessionSpec,
    SimPlantSpec,
    apply_settings,
    parse_spec,
    redact_spec,
    spec_kind,
    stored_spec,
)
from app.session.twin import TwinJobs, TwinProgress, TwinResult, pretrain_on_twins, tune_twin
from app.session.variant import PRODUCT, TuningVariant
from app.session.vocabulary import ACTIVE_STATES, ENDED_STATES
from app.session.worker import Worker as _Worker
from app.settings import Settings
from app.storage.store import Store, new_id
from app.storage.targets import carry_forward
from app.storage.typed_rows import EstopReply, SafetyView, SessionRow, SessionSummary, SessionView
from app.storage.visitstore import session_visit
from plant.protocol import Plant
from plant.types import (
    PHASES,
    EmergencyStopLatchedError,
    GaitCycle,
    ImpedanceParams,
    OutOfBoundsError,
    ParamBounds,
    PlantError,
)

log = logging.getLogger(__name__)


def _with_twin(
    spec: SessionSpec, params: dict[str, Any], policy_id: str | None, policy: dict[str, Any]
) -> SessionSpec:
    """The spec starting from the twin's set and, for every phase the twin policy trained
    that does not name a pre-trained policy of the clinician's, from that policy."""
    phases: dict[str, Any] = {str(k): v for k, v in spec.phases.items()}
    for p in policy if policy_id else ():
        if spec.phase(p).initial_policy != "pretrained":
            phases[p] = spec.phase(p).model_copy(
                update={"initial_policy": "pretrained", "policy_id": policy_id}
            )
    return spec.model_copy(update={"initial_params": params, "phases": phases})


def _progress_json(p: TwinProgress) -> dict[str, Any]:
    best = round(p.best_score, 4) if math.isfinite(p.best_score) else None
    return {"stage": p.stage, "evaluations": p.evaluations, "budget": p.budget, "best_score": best}


def _owner_alive(row: dict[str, Any]) -> bool:
    """True when the recorded owner process runs on this host (and is not this process)."""
    pid, host = row.get("owner_pid"), row.get("owner_host")
    if pid is None or host != socket.gethostname() or pid == os.getpid():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _fix_for(state: str) -> str:
    """What the clinician can do with a session that cannot start, by its state."""
    if state in ("paused", "interrupted"):
        return "press Resume to continue this session"
    if state == "running":
        return "the session is already running"
    return (
        "this session has ended and cannot be restarted: create a new session "
        "(it can start from this session's final parameters)"
    )


ACTIVE = tuple(sorted(ACTIVE_STATES))
ENDED = tuple(sorted(ENDED_STATES))
ESTOP_WRITE_WAIT_S = 0.05
"""How long (s) the e-stop reply waits for its rows to be stored; after that it answers from
the plant's acknowledgment and the journal writes them when storage allows."""
CONFIRM_POLL_S = 0.05
"""Interval (s) at which an unconfirmed emergency stop is checked for the plant's latch."""


def patient_period_s(spec: SessionSpec, patient: dict[str, Any]) -> float | None:
    """Stride period (s) the plausibility gate expects: the sim preset's for a simulated
    plant, else 120 / the patient's cadence (steps/min) when it is recorded."""
    if isinstance(spec.plant, SimPlantSpec):
        from sim.patients import OFFERED

        person = OFFERED.get(spec.plant.preset)
        if person is not None:
            return float(person.period_s)
    cadence = (patient.get("data") or {}).get("cadence_steps_per_min")
    if isinstance(cadence, int | float) and 30 <= cadence <= 200:
        return 120.0 / float(cadence)
    return None


def _new_latch() -> str:
    """A fresh opaque latch id (`safety.latch`)."""
    return new_id()[:16]


def _newer_latch() -> ConflictError:
    return ConflictError(
        "an emergency stop came after the one shown: nothing released, the knee stays latched",
        field="latch",
        fix="reload the session, review the new emergency stop, and release it if safe",
    )


def _close(plant: Plant) -> None:
    """Close a plant's link without sending anything (Plant.close)."""
    try:
        plant.close()
    except Exception:
        log.exception("closing a plant failed")


def _unknown_bounds(plant: PlantSpec) -> None:
    """Bounds of a custom factory's plants are not known before one is built."""
    return None


class SessionManager(ApprovalControls):
    """Owns the running sessions of one process (approve mode: app.session.approvals)."""

    def __init__(
        self,
        store: Store,
        bus: Bus,
        settings: Settings | None = None,
        plant_factory: PlantFactory | None = None,
        plant_bounds: PlantBounds | None = None,
    ) -> None:
        """plant_factory builds the plants (default make_plant); plant_bounds tells the bounds
        those plants declare before one is built (default: bounds_for with the default
        factory; unknown, so checked only at start against describe(), with another one)."""
        self.store, self.bus = store, bus
        self.settings = settings or Settings()
        self._factory: PlantFactory = plant_factory or make_plant
        self._bounds: PlantBounds = plant_bounds or (
            bounds_for if plant_factory is None else _unknown_bounds
        )
        self._lock = threading.Lock()
        self._workers: dict[str, _Worker] = {}
        self._latched: dict[str, Plant] = {}  # estopped sessions' plants, until released
        # the latch in force per session (opaque id, `safety.latch`), set by every e-stop under
        # _lock with the plant it goes to, cleared by the release it was shown to
        self._latch_ids: dict[str, str] = {}
        self._release_locks: dict[str, threading.Lock] = {}  # one release at a time
        self._open_locks: dict[str, threading.Lock] = {}  # one plant opened at a time
        self._claims: dict[str, str] = {}  # device address or id -> the session that owns it
        # the tuning variant of a session created with one other than PRODUCT, until it starts
        self._variants: dict[str, TuningVariant] = {}
        self._journal = Journal(on_thread_end=store.release)
        self._safe_sets: dict[str, ImpedanceParams] = {}  # what a release sets the knee to
        self._estopping: Counter[str] = Counter()  # e-stops under way: their plant stays open
        self._stop_caps: dict[str, str] = {}  # session id -> its stop capability (e-stop only)
        # session fields the journal has not stored yet (state, reason, ended_at)
        self._overlay: dict[str, dict[str, Any]] = {}
        self._closing = threading.Event()
        self._twins = TwinJobs()
        self._mark_interrupted()

    # -- bookkeeping ----------------------------------------------------------------------
    def _mark_interrupted(self) -> None:
        """Sessions left running or paused by a process that ended are now interrupted.

        A session whose owner process is still alive on this host is left alone.
        """
        owners = {
            r["id"]: r for r in self.store.rows("SELECT id, owner_pid, owner_host FROM sessions")
        }
        for s in self.store.list_sessions():
            if s["state"] in ACTIVE and not _owner_alive(owners.get(s["id"], {})):
                ev = records.event(
                    s["id"],
                    s["update_index"],
                    "interrupted",
                    "the process ended during the session; resume to continue",
                    "system",
                )
                with self.store.transaction() as db:
                    self.store.set_session(db, s["id"], state="interrupted", reason="process ended")
                    self.store.add_event(db, ev)

    def _spec(self, sid: str) -> SessionSpec:
        return stored_spec(self.store.get_session(sid)["spec"])

    def _worker(self, sid: str) -> _Worker | None:
        with self._lock:
            w = self._workers.get(sid)
        return w if w is not None and w.thread.is_alive() else None

    def _require_worker(self, sid: str, action: str) -> _Worker:
        """The running worker of the session; ConflictError when there is none, or when an
        emergency stop came (the engine applies nothing more: the answer says so)."""
        w = self._worker(sid)
        if w is not None and w.control.estop:
            raise estopped_first(sid, action)
        if w is None:
            row = self._row(sid)
            if row["state"] in ACTIVE:
                raise self._not_here(sid, row, action)
            state = row["state"]
            raise ConflictError(
                f"cannot {action} session {sid!r} in state {state!r}",
                field="state",
                fix="start the session first" if state == "created" else _fix_for(state),
            )
        return w

    def _audit(self, actor: str, action: str, sid: str, **details: Any) -> None:
        self.store.audit(actor, f"session.{action}", sid, {"session_id": sid, **details})

    # -- lifecycle ------------------------------------------------------------------------
    def create(
        self, spec: SessionSpec | dict[str, Any], actor: str, variant: TuningVariant = PRODUCT
    ) -> SessionView:
        """Validate the spec (settings fill what it leaves out: max_updates,
        cycles_per_update, safety_bound_deg, the sim pace), check the patient (a sim session
        walks with the patient's body unless the spec says otherwise), store the session in
        state created.

        variant: how the tuner runs (app.session.variant); the HTTP API always runs PRODUCT,
        the research harness and the twin's pre-training pass their own. It is kept with the
        session's engine snapshot from its first update on."""
        s = parse_spec(
            apply_settings(spec, self.settings), generated_patients=variant.generated_patients
        )
        s = with_patient_body(s, self.store.get_patient(s.patient_id))
        if s.initial_params is None and isinstance(s.plant, SimPlantSpec):
            # the simulated knee "holds" the set last deployed to this patient's sim knee
            held = deploy.last_deployed_sim(self.store, s.patient_id)
            if held is not None:
                s = s.model_copy(update={"initial_params": held})
        if s.initial_params is not None:
            init = s.initial()
            assert init is not None
            # bounds are the plant's: known now for a sim plant, checked against describe()
            # when start() builds any other plant
            bounds = self._bounds(s.plant)
            if bounds is not None and bounds.violations(init):
                raise InvalidInputError(
                    "initial parameters outside the plant's bounds: "
                    + "; ".join(bounds.violations(init)),
                    field="initial_params",
                    fix="choose values inside the ranges shown",
                )
        if isinstance(s.plant, SimPlantSpec):
            from sim.patients import OFFERED, UnknownPatientError, get_patient

            try:
                get_patient(s.plant.preset)  # a preset, a hard case or gen<seed>_<index>
            except UnknownPatientError:
                raise InvalidInputError(
                    f"unknown sim patient preset {s.plant.preset!r}",
                    field="plant.preset",
                    fix=f"use one of {', '.join(OFFERED)}",
                ) from None
        for name in s.tuned_phases():
            opt = s.phase(name)
            if opt.initial_policy == "pretrained" and opt.policy_id:
                pretrained_h(self.store, opt.policy_id, name, opt.features)
        sid, now = new_id(), time.time()
        with self.store.transaction() as db:
            self.store.insert(
                db,
                "sessions",
                {
                    "id": sid,
                    "patient_id": s.patient_id,
                    "visit_id": session_visit(self.store, db, s.patient_id, actor, now),
                    "mode": s.mode,
                    "state": "created",
                    "reason": None,
                    "spec_json": s.model_dump_json(),
                    "update_index": 0,
                    "engine_json": None,
                    "created_by": actor,
                    "created_at": now,
                    "updated_at": now,
                },
            )
            # the patient's last target carries to the next visit (app.storage.targets)
            carry_forward(self.store, db, sid, s.patient_id, actor)
        if variant != PRODUCT:
            with self._lock:
                self._variants[sid] = variant
        self._audit(actor, "create", sid)
        self.bus.publish(
            sid, {"type": "status", "state": "created", "update_index": 0, "reason": None}
        )
        if s.twin is not None:
            self._start_twin(sid, s, variant)
        return self.get(sid)

    # -- virtual twin warm start (app.session.twin) -----------------------------------------
    def _start_twin(self, sid: str, s: SessionSpec, variant: TuningVariant) -> None:
        """Tune the patient's twin in the background; its result is stored as a twin_ready
        event (details: TwinResult.to_json, or error) and published as a `twin` message."""
        from sim.params import DEFAULT_BOUNDS, START_PARAMS

        assert s.twin is not None
        record = dict(self.store.get_patient(s.patient_id))
        bounds = self._bounds(s.plant) or DEFAULT_BOUNDS  # a device checks its own at start
        initial = s.initial() or START_PARAMS
        twin = s.twin
        budget = twin.evaluations

        def run(progress: Any, should_stop: Any) -> TwinResult:
            res = tune_twin(
                record, initial, bounds, budget=budget, seed=s.seed,
                safety_bound_deg=s.safety_bound_deg, target_curve=s.target_curve,
                timing=variant.timing, mode=s.mode, ensemble=twin.ensemble,
                on_progress=progress,
                should_stop=should_stop,
            )  # fmt: skip
            if twin.pretrain and res.accepted and not should_stop():
                res.policy, res.policy_refused = pretrain_on_twins(
                    record, s, variant, ImpedanceParams.from_mapping(res.params), bounds,
                    ensemble=twin.ensemble, seed=s.seed, manager_cls=SessionManager,
                    on_progress=progress, should_stop=should_stop,
                )  # fmt: skip
            return res

        def progress(p: TwinProgress) -> None:
            self.bus.publish(sid, {"type": "twin", "state": "tuning", **_progress_json(p)})

        def done(res: TwinResult | None, err: str) -> None:
            if res is None:
                msg = f"virtual twin failed ({err}): the session keeps its start"
            elif res.accepted:
                msg = (
                    f"virtual twin tuned with {res.evaluations} sets tried: score "
                    f"{res.start_score:.2f} -> {res.score:.2f}; the session starts from it"
                )
            else:
                msg = f"virtual twin set not used ({res.reason}): the session keeps its start"
            details: dict[str, Any] = {"error": err} if res is None else res.to_json()
            spec_now, new = self._spec(sid), None
            if res is not None and res.accepted:
                if res.policy:
                    from app.pretrain import store_policy

                    meta = {"name": "virtual twin", "algorithm": "pice",
                            "refused": res.policy_refused, "session_id": sid,
                            "model_map": res.model_map}  # fmt: skip
                    details["policy_id"] = store_policy(self.store, res.policy, meta)
                new = _with_twin(spec_now, res.params, details.get("policy_id"), res.policy)
                details["entered_params"] = spec_now.initial_params
            ev = records.event(sid, 0, "twin_ready", msg, "system", None, details)
            with self.store.transaction() as db:
                self.store.add_event(db, ev)
                if new is not None:  # the session now starts (and resumes) from the twin's
                    self.store.set_session(db, sid, spec_json=new.model_dump_json())
            records.publish_event(self.bus, ev)
            self.bus.publish(sid, {"type": "twin", "state": "done", **details})

        self._twins.start(sid, run, progress, done, budget)

    def twin_of(self, sid: str) -> dict[str, Any] | None:
        """The session's twin: {"state": "tuning", evaluations, budget, best_score} while
        its search runs, {"state": "done", **result} once it ended, {"state": "lost"} when
        the process that ran it ended first; None for a session without twin."""
        if not (self.store.get_session(sid)["spec"] or {}).get("twin"):  # as stored: never
            return None  # a spec parse here (a row that no longer fits its schema is a 409)
        p = self._twins.progress(sid)
        if p is not None:
            return {"state": "tuning", **_progress_json(p)}
        ready = [e for e in self.store.list_events(sid) if e["kind"] == "twin_ready"]
        if ready:
            return {"state": "done", **ready[-1]["details"]}
        return {"state": "lost"}

    def wait_twin(self, sid: str, timeout_s: float | None = None) -> dict[str, Any] | None:
        """Block until the session's twin search ended (or timeout_s); twin_of afterwards."""
        self._twins.join(sid, timeout_s)
        return self.twin_of(sid)

    def _claim(self, sid: str, keys: builtins.list[str]) -> None:
        """Make `sid` the one controller of the device known by `keys` (its address, its id
        from welcome); ConflictError (409) naming the session that owns it already."""
        with self._lock:
            for key in keys:
                owner = self._claims.get(key)
                if owner is not None and owner != sid:
                    raise ConflictError(
                        f"the knee {key.split(':', 1)[1]!r} is controlled by session {owner!r}: "
                        "one knee has one controller",
                        field="plant",
                        fix=f"stop (or emergency-stop and release) session {owner} first",
                    )
            for key in keys:
                self._claims[key] = sid

    def _unclaim(self, sid: str) -> None:
        """The session no longer holds a device (ended and not latched, or released)."""
        with self._lock:
            for key in [k for k, v in self._claims.items() if v == sid]:
                del self._claims[key]

    def _build_plant(self, sid: str, spec: SessionSpec) -> Plant:
        """The session's plant, once the device it names is claimed for it (by address, then
        by the id its welcome gave); ConflictError when it is unavailable or owned."""
        address = getattr(spec.plant, "address", None)
        if isinstance(address, str):
            self._claim(sid, [f"address:{address.rstrip('/').lower()}"])
        patient = self.store.get_patient(spec.patient_id)
        try:
            plant = self._factory(spec.plant, patient, spec.mode, spec.seed, sid)
        except PlantError as e:
            raise ConflictError(
                f"plant unavailable: {e}",
                field="plant",
                fix="check the plant (device switched on and paired?)",
            ) from None
        device_id = plant.device_id
        if device_id is not None:
            try:
                self._claim(sid, [f"device:{device_id}"])
            except ConflictError:
                _close(plant)
                raise
        return plant

    def _launch(self, sid: str, actor: str, resume: dict[str, Any] | None) -> None:
        spec = self._spec(sid)
        try:  # a failed start holds no device (a refused claim took none)
            plant = self._build_plant(sid, spec)
            self._start_worker(sid, actor, resume, spec, plant)
        except BaseException:
            with self._lock:
                latched = sid in self._latch_ids  # an e-stop during the start: still held
            if not latched:
                self._unclaim(sid)
            raise

    def _start_worker(
        self,
        sid: str,
        actor: str,
        resume: dict[str, Any] | None,
        spec: SessionSpec,
        plant: Plant,
    ) -> None:
        patient = self.store.get_patient(spec.patient_id)
        with self.store.transaction() as db:
            self.store.set_session(db, sid, owner_pid=os.getpid(), owner_host=socket.gethostname())
        control = Control(actor=actor)
        try:
            with self._lock:
                variant = self._variants.pop(sid, None)
            if variant is None:  # a resumed session runs the variant it ran before
                variant = TuningVariant.from_json(None if resume is None else resume.get("variant"))
            engine = SessionEngine(
                self.store,
                self.bus,
                sid,
                spec,
                plant,
                control,
                link_poll_s=self.settings.link_poll_s,
                resume=resume,
                period_s=patient_period_s(spec, patient),
                variant=variant,
            )
        except OutOfBoundsError as e:
            plant.stop()
            raise InvalidInputError(
                str(e),
                field="initial_params",
                fix="choose initial parameters inside the plant's bounds",
            ) from None
        except Exception:
            plant.stop()
            raise
        thread = threading.Thread(
            target=self._run_worker, args=(sid, engine, plant), name=f"session-{sid[:8]}",
            daemon=True,
        )  # fmt: skip
        with self._lock:  # an e-stop before this point found no worker: it latched alone
            estopped = sid in self._latch_ids
            if not estopped:
                self._workers[sid] = _Worker(thread, control, plant, engine)
        if estopped:
            plant.emergency_stop("clinician emergency stop")  # nothing else reaches it
            self._park(sid, plant)
            raise ConflictError(
                f"session {sid!r} was emergency-stopped while it started: nothing was applied",
                field="state",
                fix="release the emergency stop, then create a new session",
            )
        thread.start()

    def _run_worker(self, sid: str, engine: SessionEngine, plant: Plant) -> None:
        """Worker thread: run the engine (a latched plant is kept until its release), then
        release everything else the session held (its worker entry: thread, plant and
        engine, and its bus history), so memory stays flat however many sessions run."""
        parked = False
        try:
            if engine.run() == "estopped":
                with self._lock:  # a latch of the engine's own (a fault, the knee's button)
                    self._latch_ids.setdefault(sid, _new_latch())
                self._park(sid, plant)
                parked = True
        finally:
            with self._lock:
                w = self._workers.get(sid)
                if w is not None and w.engine is engine:
                    del self._workers[sid]
            if not parked:
                self._unclaim(sid)
            self.bus.retire(sid)

    def _park(self, sid: str, plant: Plant) -> None:
        """Keep a latched plant until the release. A device that holds its latch by itself
        (capability estop_latch) is closed once it confirmed the latch (the release connects
        again); until then it stays open so that the stop is re-sent on reconnection."""
        try:
            safe: ImpedanceParams | None = plant.describe().safe_params
        except PlantError:
            safe = None
        with self._lock:  # one link per knee: a plant parked before this one is closed
            old = self._latched.get(sid)
            drop = old if old is not plant else None
            if drop is not None and self._estopping[sid]:
                drop = plant  # an e-stop is sending through the parked one: keep it
            else:
                self._latched[sid] = plant
            if safe is not None:
                self._safe_sets[sid] = safe
        if drop is not None:
            _close(drop)
            if drop is plant:
                return
        if plant.is_latched():
            self._close_if_self_latching(sid, plant)
        else:
            self._watch_confirmation(sid, plant)

    def _close_if_self_latching(self, sid: str, plant: Plant) -> None:
        try:
            self_latching = "estop_latch" in plant.describe().capabilities
        except PlantError:
            return
        if not self_latching:
            return
        with self._lock:
            if self._estopping[sid]:
                return  # an e-stop is sending through it; it parks the plant when done
            if self._latched.get(sid) is plant:
                del self._latched[sid]
        _close(plant)

    def _watch_confirmation(self, sid: str, plant: Plant) -> None:
        """Record the plant's confirmation of an e-stop that could not be confirmed at once
        (device link down): event estop_confirmed and a safety message."""
        if plant.is_latched():
            return

        def watch() -> None:
            while not self._closing.is_set():
                with self._lock:
                    if self._latched.get(sid, plant) is not plant:
                        return  # released or replaced
                if plant.is_latched():
                    row = self.store.get_session(sid)
                    ev = records.event(
                        sid, row["update_index"], "estop_confirmed",
                        "emergency stop confirmed by the plant: the knee is latched", "plant",
                    )  # fmt: skip
                    self._record(sid, ev, {"reason": "emergency stop"})
                    records.publish_event(self.bus, ev)
                    records.publish_safety(self.bus, sid, plant.is_linked(), True, True)
                    self._close_if_self_latching(sid, plant)
                    return
                self._closing.wait(CONFIRM_POLL_S)

        threading.Thread(target=watch, name=f"estop-confirm-{sid[:8]}", daemon=True).start()

    def start(self, sid: str, actor: str) -> SessionView:
        """Start a created session in a worker thread."""
        state = self.store.get_session(sid)["state"]
        if state != "created":
            raise ConflictError(
                f"session {sid!r} is {state}, not created",
                field="state",
                fix=_fix_for(state),
            )
        twin = self.twin_of(sid)
        if twin is not None and twin["state"] != "done":
            if twin["state"] == "lost":  # the process that tuned it ended: tune again
                with self._lock:
                    variant = self._variants.get(sid, PRODUCT)
                self._start_twin(sid, self._spec(sid), variant)
                twin = self.twin_of(sid) or twin
            raise ConflictError(
                f"the virtual twin is still tuning ({twin.get('evaluations', 0)} of "
                f"{twin.get('budget', '?')} walks)",
                field="twin",
                fix="wait until the twin's start set is shown, then start",
            )
        self._launch(sid, actor, None)
        self._audit(actor, "start", sid)
        return self.get(sid)

    def pause(self, sid: str, actor: str, timeout_s: float = 30.0) -> SessionView:
        """Ask the engine to pause after the current update; waits until it has."""
        w = self._require_worker(sid, "pause")
        w.control.set(pause=True, actor=actor)
        self._audit(actor, "pause", sid)
        self._wait_state(sid, ("paused", *ENDED), timeout_s)
        return self.get(sid)

    def resume(self, sid: str, actor: str) -> SessionView:
        """Resume a paused session, or an interrupted one from its last stored state."""
        row = self.store.get_session(sid, with_engine=True)
        w = self._worker(sid)
        if w is not None and row["state"] in ACTIVE:
            w.control.set(pause=False, actor=actor)
        elif row["state"] == "interrupted" and w is None:
            self._launch(sid, actor, row.get("engine"))
        else:
            raise ConflictError(
                f"cannot resume session {sid!r} in state {row['state']!r}",
                field="state",
                fix="only paused or interrupted sessions resume; " + _fix_for(row["state"]),
            )
        self._audit(actor, "resume", sid)
        return self.get(sid)

    def stop(self, sid: str, actor: str, timeout_s: float = 30.0) -> SessionView:
        """Stop after the current walk (no sample from it); waits for the worker to end. An
        e-stopped session stays as it is (200: the knee stays latched)."""
        w = self._worker(sid)
        if w is None:
            row = self.store.get_session(sid)
            if row["state"] in ACTIVE:
                raise self._not_here(sid, row, "stop")
            if row["state"] == "estopped":
                # a stop after an e-stop changes nothing (the knee stays latched), and answers
                # the same whether or not the worker has ended yet
                self._audit(actor, "stop", sid)
                return self.get(sid)
            if row["state"] not in ("created", "interrupted"):
                raise ConflictError(
                    f"session {sid!r} already ended ({row['state']})",
                    field="state",
                    fix="nothing to stop",
                )
            records.set_state(self.store, sid, "stopped", "clinician stop", ended=True)
        else:
            w.control.set(stop=True, actor=actor)
            w.thread.join(timeout_s)
        self._audit(actor, "stop", sid)
        return self.get(sid)

    def _not_here(self, sid: str, row: SessionRow, action: str) -> ConflictError:
        owner = self.store.rows("SELECT owner_pid FROM sessions WHERE id = ?", (sid,))
        pid = owner[0]["owner_pid"] if owner else None
        return ConflictError(
            f"cannot {action} session {sid!r}: it is {row['state']} but not run by this "
            f"process (owner PID {pid})",
            field="state",
            fix="send the request to the process that runs the session",
        )

    def estop(self, sid: str, actor: str) -> EstopReply:
        """Emergency stop: the latched stop to the plant at once (from this thread; the
        worker only stands down), then the session ends `estopped`.

        The reply's `estop` says whether the plant confirmed the latch (`confirmed`) and the
        wall time (Unix s) of its acknowledgment. Unconfirmed (a device link down), the stop
        is re-sent on reconnection and an estop_confirmed event follows.
        """
        t0 = time.perf_counter()  # the plant first: no database access before its latch
        plant: Plant | None
        with self._lock:  # the new latch and the plant it goes to, in one step (release_estop)
            latch = _new_latch()
            self._latch_ids[sid] = latch
            w = self._workers.get(sid)
            w = w if w is not None and w.thread.is_alive() else None
            plant = w.plant if w is not None else self._latched.get(sid)
            self._estopping[sid] += 1
        sent = [False]

        def stop_sent() -> None:  # the plant may be closed (parked) from now on
            with self._lock:
                if sent[0]:
                    return
                sent[0] = True
                self._estopping[sid] -= 1
                if not self._estopping[sid]:
                    del self._estopping[sid]
                parked = plant is not None and self._latched.get(sid) is plant
            if w is not None and parked and plant is not None and plant.is_latched():
                self._close_if_self_latching(sid, plant)  # the worker parked it meanwhile

        try:
            return self._estop(sid, actor, t0, latch, w, plant, stop_sent)
        finally:
            stop_sent()

    def _estop(
        self,
        sid: str,
        actor: str,
        t0: float,
        latch: str,
        w: _Worker | None,
        plant: Plant | None,
        stop_sent: Any,
    ) -> EstopReply:
        row: SessionRow | None = None
        if w is not None:
            w.control.set(estop=True, actor=actor)  # seen by the engine before any apply
        else:
            if plant is None:
                row = self.store.get_session(sid)
                try:
                    self._stoppable(sid, row)
                except ConflictError:
                    with self._lock:  # no latch came of it
                        if self._latch_ids.get(sid) == latch:
                            del self._latch_ids[sid]
                    raise
                plant = self._shared_plant(sid)  # created, interrupted or after a restart
        confirmed = False
        if plant is not None:
            try:
                confirmed = bool(plant.emergency_stop("clinician emergency stop"))
            except Exception:  # never refuse an e-stop: report it unconfirmed
                log.exception("emergency_stop failed for session %s", sid)
        acked_at = time.time()
        ack_ms = (time.perf_counter() - t0) * 1e3
        stop_sent()
        row = row if row is not None else self.store.get_session(sid)
        if plant is not None and w is None:
            self._park(sid, plant)
        safe = plant.describe().safe_params if plant is not None else None
        knee = None if safe is None else safe.to_mapping()
        message = (
            "emergency stop: the knee is latched on its safe set until a clinician releases it"
            if confirmed
            else "emergency stop sent but NOT YET CONFIRMED by the plant (link down); it is "
            "re-sent on reconnection before anything else"
        ) + ("" if safe is None else f"; safe set: {params_text(safe)}")
        ev = records.event(
            sid, row["update_index"], "estop", message, actor, None,
            {"knee_params": knee, "confirmed": confirmed, "source": "clinician",
             "plant_ack_ms": round(ack_ms, 3) if confirmed else None, "latch": latch},
        )  # fmt: skip
        reason = "emergency stop" if confirmed else "emergency stop (not yet confirmed)"
        self._record(sid, ev, {"state": "estopped", "reason": reason, "ended_at": time.time()})
        records.publish_event(self.bus, ev)
        status: dict[str, Any] = {
            "type": "status", "state": "estopped", "update_index": row["update_index"],
            "reason": reason, "knee_params": knee,
        }  # fmt: skip
        self.bus.publish(sid, status)
        linked = plant.is_linked() if plant is not None else False
        records.publish_safety(self.bus, sid, linked, True, confirmed)
        self._journal.submit(
            "estop audit", sid, lambda: self._audit(actor, "estop", sid, confirmed=confirmed)
        )
        self._journal.wait_written(ESTOP_WRITE_WAIT_S)  # else answered from the plant's ack
        return EstopReply(
            **self.get(sid),
            estop={"confirmed": confirmed, "acked_at_wall_s": acked_at if confirmed else None,
                   "plant_ack_ms": round(ack_ms, 3) if confirmed else None},
        )  # fmt: skip

    def _record(self, sid: str, ev: Any, fields: dict[str, Any]) -> None:
        """Store an event and session fields through the journal (the safety path never waits
        on storage); until stored, get() shows the fields from memory."""
        overlay = dict(fields)
        with self._lock:
            self._overlay[sid] = overlay

        def write() -> None:
            with self.store.transaction() as db:
                self.store.add_event(db, ev)
                if fields:
                    self.store.set_session(db, sid, **fields)
            with self._lock:
                if self._overlay.get(sid) is overlay:
                    del self._overlay[sid]

        self._journal.submit(f"{ev['kind']} event", sid, write)

    def storage_status(self) -> dict[str, Any]:
        """The journal's writes waiting for storage (for /api/health)."""
        return self._journal.status()

    def _row(self, sid: str) -> SessionRow:
        """The stored session with the fields the journal has not stored yet."""
        row = self.store.get_session(sid)
        with self._lock:
            overlay = dict(self._overlay.get(sid, {}))
            w = self._workers.get(sid)
        unstored = None if w is None else w.engine.unstored
        if unstored and not overlay:  # the engine's state that storage refused (a full disk)
            overlay = dict(unstored)
        row.update(overlay)  # type: ignore[typeddict-item]
        return row

    def _stoppable(self, sid: str, row: SessionRow) -> None:
        """ConflictError when a session without a plant here cannot be e-stopped from here."""
        if row["state"] in ACTIVE:
            raise self._not_here(sid, row, "emergency-stop")
        # a knee that a success or a stop left walking on a set (deploying the result) is
        # reached again and latched; a failure's cleanup left it stopped on its safe set
        if row["state"] == "failed":
            raise ConflictError(
                f"session {sid!r} already ended ({row['state']})",
                field="state",
                fix="nothing to stop",
            )

    def _open_plant(self, sid: str) -> Plant | None:
        """A plant for a session that has none in this process (never started, interrupted,
        or estopped before a restart); None when it cannot be reached."""
        spec = self._spec(sid)
        patient = self.store.get_patient(spec.patient_id)
        try:
            return self._factory(spec.plant, patient, spec.mode, spec.seed, sid)
        except PlantError as e:
            log.warning("plant of session %s unavailable: %s", sid, e)
            return None

    def sound_cycles(self, sid: str) -> builtins.list[GaitCycle]:
        """The recent cycles with sound-side data of the session walking in this process
        (app.session.symmetry); ConflictError when it is not walking here."""
        w = self._worker(sid)
        if w is None:
            raise ConflictError(
                f"session {sid!r} is not walking in this server: a symmetry target is measured "
                "on the sound side while the patient walks",
                field="state",
                fix="start or resume the session, let it walk a few cycles, then ask again",
            )
        return w.engine.recent_sound_cycles()

    def plant_of(self, sid: str) -> Plant | None:
        """The plant this process holds for the session: its worker's, or the latched one
        kept until release; None otherwise."""
        w = self._worker(sid)
        if w is not None:
            return w.plant
        with self._lock:
            return self._latched.get(sid)

    def latch_id(self, sid: str) -> str | None:
        """The opaque id of the latch in force (`safety.latch`), None when none is: this
        process's, else the last stored e-stop's (its `latch`, or one named after its event)."""
        with self._lock:
            if sid in self._latch_ids:
                return self._latch_ids[sid]
        if not self._stored_latched(sid):
            return None
        rows = self.store.rows(
            "SELECT id, details_json FROM events WHERE session_id = ? AND kind = 'estop' "
            "ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        if not rows:
            return None
        stored = (rows[0].get("details") or {}).get("latch")
        return stored if isinstance(stored, str) else f"event-{rows[0]['id']}"

    def latched(self, sid: str) -> bool:
        """True while a latch is in force: an e-stop in this process not yet released, else
        the session ended estopped and no release followed its last stored e-stop."""
        with self._lock:
            if sid in self._latch_ids:
                return True
        return self._stored_latched(sid)

    def _stored_latched(self, sid: str) -> bool:
        rows = self.store.rows(
            "SELECT kind FROM events WHERE session_id = ? AND kind IN ('estop', "
            "'estop_released') ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        state = self._row(sid)["state"]
        return state == "estopped" and bool(rows) and rows[0]["kind"] == "estop"

    def release_params(self, sid: str) -> ImpedanceParams | None:
        """What the knee will be set to by a release (its safe set), when known here."""
        with self._lock:
            plant = self._latched.get(sid)
            known = self._safe_sets.get(sid)
        if plant is not None:
            return plant.describe().safe_params
        if known is not None:  # the latched knee's, kept when its link was closed
            return known
        rows = self.store.rows(
            "SELECT details_json FROM events WHERE session_id = ? AND kind = 'estop' "
            "ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        knee = (rows[0].get("details") or {}).get("knee_params") if rows else None
        return None if knee is None else ImpedanceParams.from_mapping(knee)

    def release_estop(
        self, sid: str, shown: ImpedanceParams, latch: str, actor: str
    ) -> SessionView:
        """The clinician's explicit release of the emergency-stop latch (audited).

        `shown` are the parameters the UI showed as what the knee will be set to; they must
        equal the plant's safe set, else nothing is released (InvalidInputError). `latch` is
        the `safety.latch` the clinician saw: a release for an older latch (an e-stop came
        after the one shown) is refused (ConflictError) and the knee stays latched, also
        when that e-stop comes while the release is on its way (the plant refuses a release
        made before its last e-stop). The plant then gets its release (a device: the wire
        reset_to_safe, acknowledged) and a plain stop that closes its link: the session
        stays estopped, with an estop_released event. Releases of one session run one at a
        time; an e-stop never waits for one.
        """
        with self._lock:
            gate = self._release_locks.setdefault(sid, threading.Lock())
        with gate:
            return self._release(sid, shown, latch, actor)

    def _release(self, sid: str, shown: ImpedanceParams, latch: str, actor: str) -> SessionView:
        row = self._row(sid)
        if row["state"] != "estopped" or not self.latched(sid):
            raise ConflictError(
                f"session {sid!r} has no emergency-stop latch to release ({row['state']})",
                field="state",
                fix="only an estopped session can be released",
            )
        stored = self._check_latch_shown(sid, latch)
        w = self._worker(sid)
        if w is not None:
            w.thread.join(10.0)  # the engine is standing down
        plant = self._latched_plant(sid)
        safe = plant.describe().safe_params
        try:
            if shown != safe:
                raise InvalidInputError(
                    "the parameters shown are not the knee's safe set: nothing released",
                    field="params",
                    fix="reload the session, review what the knee will be set to, confirm again",
                )
            with self._lock:  # the latch shown and the plant's e-stop count, in one step
                if self._latch_ids.get(sid, stored) != latch:
                    raise EmergencyStopLatchedError("an e-stop came after the latch shown")
                epoch = plant.latch_epoch()
            plant.release_latch(epoch)
        except EmergencyStopLatchedError:
            self._park(sid, plant)
            raise _newer_latch() from None
        except PlantError as e:
            self._park(sid, plant)  # a link this request opened is closed (or kept to latch)
            raise ConflictError(
                f"the plant did not confirm the release: {e}; the latch stays",
                field="plant",
                fix="wait until the link is back (indicator: linked) and release again",
            ) from None
        except BaseException:
            self._park(sid, plant)
            raise
        with self._lock:
            superseded = self._latch_ids.get(sid) != latch
            if not superseded:  # an e-stop that came meanwhile was sent after the release
                self._latch_ids.pop(sid, None)
                self._latched.pop(sid, None)
                self._safe_sets.pop(sid, None)
        if superseded:
            self._audit(actor, "release_estop", sid, superseded=True, latch=latch)
            raise _newer_latch()
        try:
            plant.stop()  # a plain stop; the link closes for good
        except Exception:
            log.exception("stop after release failed for session %s", sid)
        self._unclaim(sid)
        ev = records.event(
            sid, row["update_index"], "estop_released",
            f"emergency stop released by the clinician: the knee is on its safe set: "
            f"{params_text(safe)}",
            actor, None, {"knee_params": safe.to_mapping()},
        )  # fmt: skip
        self._record(sid, ev, {"reason": "emergency stop released"})
        records.publish_event(self.bus, ev)
        records.publish_safety(self.bus, sid, True, False, None)
        self._journal.submit(
            "release audit", sid,
            lambda: self._audit(actor, "release_estop", sid, params=safe.to_mapping(), latch=latch),
        )  # fmt: skip
        self._journal.wait_written(ESTOP_WRITE_WAIT_S)
        return self.get(sid)

    def deploy_options(self, sid: str) -> dict[str, Any]:
        """The choices of what the knee keeps (app.clinic.deploy), what it reports it holds
        now and the last deployment, for the review dialog."""
        row = self.store.get_session(sid)
        lasts = deploy.expected_lasts(self.store, sid)
        last = self.store.rows(
            "SELECT details_json, message FROM events WHERE session_id = ? AND kind = "
            "'deployed' ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        return {
            "session_id": sid,
            "state": row["state"],
            "deployable": row["state"] in deploy.DEPLOYABLE,
            "choices": deploy.options(self.store, sid),
            "knee_params": self._knee_params(sid, self._worker(sid)),
            "lasts": lasts,
            "lasts_text": None if lasts is None else LASTS[lasts],
            "deployed": None if not last else {**(last[0].get("details") or {}),
                                                "message": last[0]["message"]},
        }  # fmt: skip

    def deploy(self, sid: str, choice: str, shown: ImpedanceParams, actor: str) -> SessionView:
        """Leave the knee on the chosen set (`shown`: the values the review showed; they
        must equal the choice's, else nothing is deployed), written as its everyday set where
        the device can store one; event `deployed` (audited). The knee is claimed for the
        deployment (one knee, one controller): ConflictError when another session owns it."""
        address = getattr(self._spec(sid).plant, "address", None)
        self._claim(
            sid, [f"address:{address.rstrip('/').lower()}"] if isinstance(address, str) else []
        )
        try:
            return self._deploy(sid, choice, shown, actor)
        finally:
            with self._lock:
                latched = sid in self._latch_ids  # an e-stop during the deployment holds it
            if not latched:
                self._unclaim(sid)

    def _deploy(self, sid: str, choice: str, shown: ImpedanceParams, actor: str) -> SessionView:
        w = self._worker(sid)
        if w is not None:
            w.thread.join(10.0)  # the engine is ending
        chosen = deploy.chosen_set(self.store, sid, choice, shown)
        self._refuse_if_knee_busy(sid)
        plant = self._open_plant(sid)
        if plant is None:
            raise ConflictError(
                "the knee cannot be reached: nothing deployed",
                field="plant",
                fix="check the device (switched on, in range) and deploy again",
            )
        try:
            held, lasts, stored = deploy.put_on_knee(plant, chosen)
        except PlantError as e:
            plant.close()
            raise ConflictError(
                f"the knee did not take the set: {e}",
                field="plant",
                fix="check the device link and deploy again",
            ) from None
        label = deploy.CHOICES[choice]
        row = self.store.get_session(sid)
        if row["state"] not in deploy.DEPLOYABLE:  # an emergency stop came first: it rules
            raise ConflictError(
                f"session {sid!r} became {row['state']} during the deployment: the emergency "
                "stop's latch holds the safe set",
                field="state",
                fix="release the emergency stop first if the knee should walk again",
            )
        ev = records.event(
            sid, row["update_index"], "deployed",
            deploy.deployed_message(label, chosen, held, lasts), actor, None,
            {"choice": choice, "knee_params": held.to_mapping(), "lasts": lasts,
             "everyday_params": None if stored is None else stored.to_mapping()},
        )  # fmt: skip
        with self.store.transaction() as db:
            self.store.add_event(db, ev)
        records.publish_event(self.bus, ev)
        self.bus.publish(sid, {"type": "status", "state": row["state"],
                               "update_index": row["update_index"], "reason": row["reason"],
                               "knee_params": held.to_mapping()})  # fmt: skip
        self._audit(actor, "deploy", sid, choice=choice, params=held.to_mapping(), lasts=lasts)
        return self.get(sid)

    def _refuse_if_knee_busy(self, sid: str) -> None:
        """A deployment connects to the knee: never while another session of this process
        holds a link to the same device (its connection would be replaced)."""
        plant = self._spec(sid).plant
        if not isinstance(plant, DevicePlantSpec):
            return
        with self._lock:
            others = [o for o, w in self._workers.items() if o != sid and w.thread.is_alive()]
            others += [o for o in self._latched if o != sid]
        for o in others:
            p = self._spec(o).plant
            if isinstance(p, DevicePlantSpec) and p.address == plant.address:
                raise ConflictError(
                    f"session {o!r} holds the link to the knee at {plant.address}: nothing "
                    "deployed",
                    field="plant",
                    fix="end (or release) that session first, then deploy",
                )

    def _check_latch_shown(self, sid: str, latch: str) -> str:
        """ConflictError unless `latch` is the latch in force (an older one: a newer e-stop);
        returns it."""
        current = self.latch_id(sid)
        if current is None:
            raise ConflictError(
                f"session {sid!r} has no emergency-stop latch to release",
                field="state",
                fix="only an estopped session can be released",
            )
        if latch != current:
            raise _newer_latch()
        return current

    def _latched_plant(self, sid: str) -> Plant:
        """The plant to release: the one kept since the e-stop, else a new one (registered
        at once, so that an e-stop during this release goes through the same link)."""
        plant = self._shared_plant(sid)
        if plant is None:
            raise ConflictError(
                "the plant cannot be reached: the latch stays",
                field="plant",
                fix="check the device (switched on, in range) and try again",
            )
        return plant

    def _shared_plant(self, sid: str) -> Plant | None:
        """The session's one latched plant: the kept one, else one opened now and kept. One
        opening at a time per session, so that an e-stop and a release never reach the knee
        over two links (a device may act on frames of an old connection after a new one)."""
        with self._lock:
            gate = self._open_locks.setdefault(sid, threading.Lock())
        with gate:
            with self._lock:
                plant = self._latched.get(sid)
            if plant is not None:
                return plant
            opened = self._open_plant(sid)
            if opened is not None:
                with self._lock:
                    self._latched[sid] = opened
            return opened

    def override(self, sid: str, params: ImpedanceParams, actor: str) -> SessionView:
        """Clinician parameters: bounds-checked here, applied by the engine between updates."""
        w = self._require_worker(sid, "override")
        bad = w.plant.describe().bounds.violations(params)
        if bad:
            raise ConflictError(
                "override outside the plant's bounds: " + "; ".join(bad),
                field="params",
                fix="choose values inside the ranges shown",
            )
        w.control.set(override=params, actor=actor)
        if w.control.estop:  # the e-stop came meanwhile: the engine never applies it
            raise estopped_first(sid, "override")
        self._audit(actor, "override", sid, params=params.to_mapping())
        return self.get(sid)

    # -- queries --------------------------------------------------------------------------
    def live_params(self, sid: str) -> tuple[ImpedanceParams, ParamBounds]:
        """The parameters applied now and the plant's bounds (running or paused sessions)."""
        w = self._require_worker(sid, "adjust")
        return w.engine.params, w.plant.describe().bounds

    def get(self, sid: str) -> SessionView:
        """The stored session (spec redacted) joined with what this process knows live."""
        row = self._row(sid)
        row["spec"] = redact_spec(row["spec"])
        w = self._worker(sid)
        view = None if w is None else proposal_view(w.engine)
        if w is not None:  # as asked for: a change the loop has not taken yet counts
            approve_mode = w.engine.effective_approve_mode
        else:  # as the session left it (its last engine state), else as created
            state = self.store.engine_state(sid) or {}
            approve_mode = bool(state.get("approve_mode", row["spec"].get("approve_mode")))
        return SessionView(
            **row,
            live=w is not None,
            knee_params=self._knee_params(sid, w),
            safety=self._safety(sid, w),
            # only once committed and waiting (update_index is its own)
            proposed=None if view is None else view["params"],
            proposal=view,
            approve_mode=approve_mode,
            params=None if w is None else w.engine.params.to_mapping(),
            twin=self.twin_of(sid),
            state_kinds={p: spec_kind(row["spec"], p).describe() for p in PHASES},
        )

    def _knee_params(self, sid: str, w: _Worker | None) -> dict[str, Any] | None:
        """The parameters in force at the knee: the engine's while it runs, else what the
        plant reported it holds at the last ending, e-stop, release or deployment event."""
        if w is not None and not w.control.ending:
            return w.engine.params.to_mapping()
        rec = knee_record(self.store, sid)
        return None if rec is None else rec["knee_params"]

    def _safety(self, sid: str, w: _Worker | None) -> SafetyView:
        """The link / latch indicator: link linked | lost | null (no plant in this process),
        latched, confirmed, and release_params (what a release sets the knee to)."""
        with self._lock:
            plant = w.plant if w is not None else self._latched.get(sid)
        latched = self.latched(sid)
        release = self.release_params(sid) if latched else None
        confirmed: bool | None = None
        if latched:
            confirmed = plant.is_latched() if plant is not None else self._confirmed(sid)
        return {
            "link": None if plant is None else ("linked" if plant.is_linked() else "lost"),
            "latched": latched,
            "confirmed": confirmed,
            "release_params": None if release is None else release.to_mapping(),
            "latch": self.latch_id(sid) if latched else None,
            "storage": self._storage_view(sid),
            "stop_capability": self.stop_capability(sid),
        }

    def stop_capability(self, sid: str) -> str:
        """The session's stop capability: a secret that lets a page showing the session send
        its emergency stop, and nothing else, even once the login expired (kept in memory for
        the life of this process)."""
        with self._lock:
            return self._stop_caps.setdefault(sid, secrets.token_urlsafe(24))

    def stop_capability_valid(self, sid: str, token: str) -> bool:
        """True when `token` is this session's stop capability."""
        with self._lock:
            cap = self._stop_caps.get(sid)
        return cap is not None and hmac.compare_digest(cap.encode(), token.encode())

    def _storage_view(self, sid: str) -> dict[str, Any] | None:
        """This session's rows waiting for storage (None when none wait)."""
        status = self._journal.status(sid)
        return status if status["pending"] else None

    def _confirmed(self, sid: str) -> bool:
        """From the events: the last e-stop was confirmed at once or by estop_confirmed."""
        rows = self.store.rows(
            "SELECT kind, details_json FROM events WHERE session_id = ? AND kind IN ('estop', "
            "'estop_confirmed') ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        if not rows:
            return False
        return rows[0]["kind"] == "estop_confirmed" or bool(
            (rows[0].get("details") or {}).get("confirmed")
        )

    def list(self, patient_id: str | None = None) -> builtins.list[SessionSummary]:
        """The session list (no spec: nothing to redact)."""
        return self.store.list_sessions(patient_id)

    def _wait_state(self, sid: str, states: tuple[str, ...], timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.store.get_session(sid)["state"] in states or self._worker(sid) is None:
                return
            time.sleep(0.02)

    def wait(self, sid: str, timeout_s: float | None = None) -> SessionView:
        """Block until the session's worker ends (tests, demo); returns the session."""
        with self._lock:
            w = self._workers.get(sid)
        if w is not None:
            w.thread.join(timeout_s)
        return self.get(sid)

    def live_workers(self) -> int:
        """Worker entries held now (for tests and the soak benchmark)."""
        with self._lock:
            return len(self._workers)

    def shutdown(self, timeout_s: float = 30.0) -> None:
        """End every worker; running sessions become interrupted (resumable). Latched plants
        are closed without any stop (the knee keeps its latch)."""
        self._twins.stop_all(timeout_s)
        with self._lock:
            workers = list(self._workers.items())
        for _, w in workers:
            w.control.set(interrupt=True)
        for _, w in workers:
            w.thread.join(timeout_s)
        self._closing.set()
        self._journal.close(5.0)
        with self._lock:
            latched, self._latched = list(self._latched.values()), {}
        for plant in latched:
            try:
                plant.close()
            except Exception:
                log.exception("closing a latched plant failed")
