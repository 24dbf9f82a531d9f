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
import logging
import os
import socket
import threading
import time
from typing import Any

from app.bus import Bus
from app.errors import ConflictError, InvalidInputError
from app.session import records
from app.session.approvals import ApprovalControls
from app.session.control import Control
from app.session.engine import SessionEngine
from app.session.kinds import ACTIVE_STATES, ENDED_STATES
from app.session.learners import pretrained_h
from app.session.plants import PlantBounds, PlantFactory, PlantSpec, bounds_for, make_plant
from app.session.proposal import proposal_view
from app.session.simbody import with_patient_body
from app.session.specs import (
    SessionSpec,
    SimPlantSpec,
    apply_settings,
    parse_spec,
    redact_spec,
)
from app.session.worker import Worker as _Worker
from app.settings import Settings
from app.storage.rows import EstopReply, SafetyView, SessionRow, SessionSummary, SessionView
from app.storage.store import Store, new_id
from app.storage.visitstore import session_visit
from plant.protocol import Plant, is_linked
from plant.types import ImpedanceParams, OutOfBoundsError, ParamBounds, PlantError

log = logging.getLogger(__name__)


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
CONFIRM_POLL_S = 0.05
"""Interval (s) at which an unconfirmed emergency stop is checked for the plant's latch."""


def patient_period_s(spec: SessionSpec, patient: dict[str, Any]) -> float | None:
    """Stride period (s) the plausibility gate expects: the sim preset's for a simulated
    plant, else 120 / the patient's cadence (steps/min) when it is recorded."""
    if isinstance(spec.plant, SimPlantSpec):
        from sim.patients import PRESETS

        person = PRESETS.get(spec.plant.preset)
        if person is not None:
            return float(person.period_s)
    cadence = (patient.get("data") or {}).get("cadence_steps_per_min")
    if isinstance(cadence, int | float) and 30 <= cadence <= 200:
        return 120.0 / float(cadence)
    return None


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
        self._closing = threading.Event()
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
        return SessionSpec.model_validate(self.store.get_session(sid)["spec"])

    def _worker(self, sid: str) -> _Worker | None:
        with self._lock:
            w = self._workers.get(sid)
        return w if w is not None and w.thread.is_alive() else None

    def _require_worker(self, sid: str, action: str) -> _Worker:
        w = self._worker(sid)
        if w is None:
            row = self.store.get_session(sid)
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
    def create(self, spec: SessionSpec | dict[str, Any], actor: str) -> SessionView:
        """Validate the spec (settings fill what it leaves out: max_updates,
        cycles_per_update, safety_bound_deg, the sim pace), check the patient (a sim session
        walks with the patient's body unless the spec says otherwise), store the session in
        state created."""
        s = parse_spec(apply_settings(spec, self.settings))
        s = with_patient_body(s, self.store.get_patient(s.patient_id))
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
            from sim.patients import PRESETS, UnknownPatientError, get_patient

            try:
                get_patient(s.plant.preset)  # a preset, a hard case or gen<seed>_<index>
            except UnknownPatientError:
                raise InvalidInputError(
                    f"unknown sim patient preset {s.plant.preset!r}",
                    field="plant.preset",
                    fix=f"use one of {', '.join(PRESETS)}",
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
        self._audit(actor, "create", sid)
        self.bus.publish(
            sid, {"type": "status", "state": "created", "update_index": 0, "reason": None}
        )
        return self.get(sid)

    def _launch(self, sid: str, actor: str, resume: dict[str, Any] | None) -> None:
        spec = self._spec(sid)
        patient = self.store.get_patient(spec.patient_id)
        try:
            plant = self._factory(spec.plant, patient, spec.mode, spec.seed, sid)
        except PlantError as e:
            raise ConflictError(
                f"plant unavailable: {e}",
                field="plant",
                fix="check the plant (device switched on and paired?)",
            ) from None
        with self.store.transaction() as db:
            self.store.set_session(db, sid, owner_pid=os.getpid(), owner_host=socket.gethostname())
        control = Control(actor=actor)
        try:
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
        with self._lock:
            self._workers[sid] = _Worker(thread, control, plant, engine)
        thread.start()

    def _run_worker(self, sid: str, engine: SessionEngine, plant: Plant) -> None:
        """Worker thread: run the engine (a latched plant is kept until its release), then
        release everything else the session held (its worker entry: thread, plant and
        engine, and its bus history), so memory stays flat however many sessions run."""
        try:
            if engine.run() == "estopped":
                self._park(sid, plant)
        finally:
            with self._lock:
                w = self._workers.get(sid)
                if w is not None and w.engine is engine:
                    del self._workers[sid]
            self.bus.retire(sid)

    def _park(self, sid: str, plant: Plant) -> None:
        """Keep a latched plant until the release. A device that holds its latch by itself
        (capability estop_latch) is closed once it confirmed the latch (the release connects
        again); until then it stays open so that the stop is re-sent on reconnection."""
        with self._lock:
            self._latched[sid] = plant
        if plant.is_latched():
            self._close_if_self_latching(sid, plant)
        else:
            self._watch_confirmation(sid, plant)

    def _close_if_self_latching(self, sid: str, plant: Plant) -> None:
        try:
            self_latching = "estop_latch" in plant.describe().capabilities
        except PlantError:
            return
        close = getattr(plant, "close", None)
        if not self_latching or not callable(close):
            return
        with self._lock:
            if self._latched.get(sid) is plant:
                del self._latched[sid]
        try:
            close()
        except Exception:
            log.exception("closing the latched plant of session %s failed", sid)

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
                    with self.store.transaction() as db:
                        self.store.add_event(db, ev)
                        self.store.set_session(db, sid, reason="emergency stop")
                    records.publish_event(self.bus, ev)
                    records.publish_safety(self.bus, sid, is_linked(plant), True, True)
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
        """Stop after the current walk (no sample from it); waits for the worker to end."""
        w = self._worker(sid)
        if w is None:
            row = self.store.get_session(sid)
            if row["state"] in ACTIVE:
                raise self._not_here(sid, row, "stop")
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
        w = self._worker(sid)
        plant: Plant | None
        row: SessionRow | None = None
        if w is not None:
            w.control.set(estop=True, actor=actor)  # seen by the engine before any apply
            plant = w.plant
        else:
            with self._lock:
                plant = self._latched.get(sid)
            if plant is None:
                row = self.store.get_session(sid)
                if row["state"] in ACTIVE:
                    raise self._not_here(sid, row, "emergency-stop")
                if row["state"] in ("succeeded", "stopped", "failed"):
                    raise ConflictError(
                        f"session {sid!r} already ended ({row['state']})",
                        field="state",
                        fix="nothing to stop",
                    )
                plant = self._open_plant(sid)  # created, interrupted or after a restart
        confirmed = False
        if plant is not None:
            try:
                confirmed = bool(plant.emergency_stop("clinician emergency stop"))
            except Exception:  # never refuse an e-stop: report it unconfirmed
                log.exception("emergency_stop failed for session %s", sid)
        acked_at = time.time()
        ack_ms = (time.perf_counter() - t0) * 1e3
        row = row if row is not None else self.store.get_session(sid)
        if plant is not None and w is None:
            self._park(sid, plant)
        knee = plant.describe().safe_params.to_mapping() if plant is not None else None
        message = (
            "emergency stop: the knee is latched on its safe set until a clinician releases it"
            if confirmed
            else "emergency stop sent but NOT YET CONFIRMED by the plant (link down); it is "
            "re-sent on reconnection before anything else"
        )
        ev = records.event(
            sid, row["update_index"], "estop", message, actor, None,
            {"knee_params": knee, "confirmed": confirmed, "source": "clinician",
             "plant_ack_ms": round(ack_ms, 3) if confirmed else None},
        )  # fmt: skip
        reason = "emergency stop" if confirmed else "emergency stop (not yet confirmed)"
        with self.store.transaction() as db:
            self.store.add_event(db, ev)
            self.store.set_session(db, sid, state="estopped", reason=reason, ended_at=time.time())
        records.publish_event(self.bus, ev)
        status: dict[str, Any] = {
            "type": "status", "state": "estopped", "update_index": row["update_index"],
            "reason": reason, "knee_params": knee,
        }  # fmt: skip
        self.bus.publish(sid, status)
        linked = is_linked(plant) if plant is not None else False
        records.publish_safety(self.bus, sid, linked, True, confirmed)
        self._audit(actor, "estop", sid, confirmed=confirmed)
        return EstopReply(
            **self.get(sid),
            estop={"confirmed": confirmed, "acked_at_wall_s": acked_at if confirmed else None,
                   "plant_ack_ms": round(ack_ms, 3) if confirmed else None},
        )  # fmt: skip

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

    def plant_of(self, sid: str) -> Plant | None:
        """The plant this process holds for the session: its worker's, or the latched one
        kept until release; None otherwise."""
        w = self._worker(sid)
        if w is not None:
            return w.plant
        with self._lock:
            return self._latched.get(sid)

    def latched(self, sid: str) -> bool:
        """True when the session ended estopped and no release followed its last e-stop."""
        rows = self.store.rows(
            "SELECT kind FROM events WHERE session_id = ? AND kind IN ('estop', "
            "'estop_released') ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        state = self.store.get_session(sid)["state"]
        return state == "estopped" and bool(rows) and rows[0]["kind"] == "estop"

    def release_params(self, sid: str) -> ImpedanceParams | None:
        """What the knee will be set to by a release (its safe set), when known here."""
        with self._lock:
            plant = self._latched.get(sid)
        if plant is not None:
            return plant.describe().safe_params
        rows = self.store.rows(
            "SELECT details_json FROM events WHERE session_id = ? AND kind = 'estop' "
            "ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        knee = (rows[0].get("details") or {}).get("knee_params") if rows else None
        return None if knee is None else ImpedanceParams.from_mapping(knee)

    def release_estop(self, sid: str, shown: ImpedanceParams, actor: str) -> SessionView:
        """The clinician's explicit release of the emergency-stop latch (audited).

        `shown` are the parameters the UI showed as what the knee will be set to; they must
        equal the plant's safe set, else nothing is released (ConflictError). The plant then
        gets its release (a device: the wire reset_to_safe, acknowledged) and a plain stop:
        the session stays estopped, with an estop_released event.
        """
        row = self.store.get_session(sid)
        if row["state"] != "estopped" or not self.latched(sid):
            raise ConflictError(
                f"session {sid!r} has no emergency-stop latch to release ({row['state']})",
                field="state",
                fix="only an estopped session can be released",
            )
        w = self._worker(sid)
        if w is not None:
            w.thread.join(10.0)  # the engine is standing down
        with self._lock:
            plant = self._latched.get(sid)
        if plant is None:
            plant = self._open_plant(sid)
            if plant is None:
                raise ConflictError(
                    "the plant cannot be reached: the latch stays",
                    field="plant",
                    fix="check the device (switched on, in range) and try again",
                )
        safe = plant.describe().safe_params
        if shown != safe:
            raise InvalidInputError(
                "the parameters shown are not the knee's safe set: nothing released",
                field="params",
                fix="reload the session, review what the knee will be set to, confirm again",
            )
        try:
            plant.release_emergency_stop()
        except PlantError as e:
            raise ConflictError(
                f"the plant did not confirm the release: {e}; the latch stays",
                field="plant",
                fix="wait until the link is back (indicator: linked) and release again",
            ) from None
        with self._lock:
            self._latched.pop(sid, None)
        try:
            plant.stop()
        except Exception:
            log.exception("stop after release failed for session %s", sid)
        ev = records.event(
            sid, row["update_index"], "estop_released",
            "emergency stop released by the clinician: the knee is on its safe set",
            actor, None, {"knee_params": safe.to_mapping()},
        )  # fmt: skip
        with self.store.transaction() as db:
            self.store.add_event(db, ev)
            self.store.set_session(db, sid, reason="emergency stop released")
        records.publish_event(self.bus, ev)
        records.publish_safety(self.bus, sid, True, False, None)
        self._audit(actor, "release_estop", sid, params=safe.to_mapping())
        return self.get(sid)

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
        self._audit(actor, "override", sid, params=params.to_mapping())
        return self.get(sid)

    # -- queries --------------------------------------------------------------------------
    def live_params(self, sid: str) -> tuple[ImpedanceParams, ParamBounds]:
        """The parameters applied now and the plant's bounds (running or paused sessions)."""
        w = self._require_worker(sid, "adjust")
        return w.engine.params, w.plant.describe().bounds

    def get(self, sid: str) -> SessionView:
        """The stored session (spec redacted) joined with what this process knows live."""
        row = self.store.get_session(sid)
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
        )

    def _knee_params(self, sid: str, w: _Worker | None) -> dict[str, Any] | None:
        """The parameters in force at the knee: the engine's while it runs, else the safe
        set every stop left it on (from the last ending event)."""
        if w is not None and not w.control.ending:
            return w.engine.params.to_mapping()
        rows = self.store.rows(
            "SELECT details_json FROM events WHERE session_id = ? AND kind IN ('stopped', "
            "'failed', 'succeeded', 'estop', 'estop_released') ORDER BY id DESC LIMIT 1",
            (sid,),
        )
        if not rows:
            return None
        knee = (rows[0].get("details") or {}).get("knee_params")
        return knee if isinstance(knee, dict) else None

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
            "link": None if plant is None else ("linked" if is_linked(plant) else "lost"),
            "latched": latched,
            "confirmed": confirmed,
            "release_params": None if release is None else release.to_mapping(),
        }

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
        with self._lock:
            workers = list(self._workers.items())
        for _, w in workers:
            w.control.set(interrupt=True)
        for _, w in workers:
            w.thread.join(timeout_s)
        self._closing.set()
        with self._lock:
            latched, self._latched = list(self._latched.values()), {}
        for plant in latched:
            close = getattr(plant, "close", None)
            try:
                if callable(close):
                    close()
            except Exception:
                log.exception("closing a latched plant failed")
