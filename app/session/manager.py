"""SessionManager: create, run and steer tuning sessions, each in its own worker thread.

Sessions run concurrently (one thread per running session, so sim work never blocks the
server's event loop). The engine (app.session.engine) is the single writer of a running session's
state; the manager writes only creation, the emergency stop (at once: the plant is reset to
its safe set from the caller's thread) and the interrupted mark of sessions that a previous
process left running. A session cut short by a crash or shutdown is resumed from the engine
snapshot stored with its last committed update.
"""

from __future__ import annotations

import builtins
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.bus import Bus
from app.errors import ConflictError, InvalidInputError
from app.session import records
from app.session.control import Control
from app.session.engine import SessionEngine
from app.session.learners import pretrained_h
from app.session.plants import make_plant
from app.session.specs import DevicePlantSpec, SessionSpec, SimPlantSpec, parse_spec
from app.settings import Settings
from app.storage.store import Store, new_id
from plant.protocol import Plant
from plant.types import ImpedanceParams, OutOfBoundsError, PlantError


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


PlantFactory = Callable[[SimPlantSpec | DevicePlantSpec, dict[str, Any], str, int], Plant]
ACTIVE = ("running", "paused")


@dataclass
class _Worker:
    thread: threading.Thread
    control: Control
    plant: Plant
    engine: SessionEngine


class SessionManager:
    """Owns the running sessions of one process."""

    def __init__(
        self,
        store: Store,
        bus: Bus,
        settings: Settings | None = None,
        plant_factory: PlantFactory | None = None,
    ) -> None:
        self.store, self.bus = store, bus
        self.settings = settings or Settings()
        self._factory: PlantFactory = plant_factory or make_plant
        self._lock = threading.Lock()
        self._workers: dict[str, _Worker] = {}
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
            state = self.store.get_session(sid)["state"]
            raise ConflictError(
                f"cannot {action} session {sid!r} in state {state!r}",
                field="state",
                fix="start or resume the session first",
            )
        return w

    def _audit(self, actor: str, action: str, sid: str, **details: Any) -> None:
        self.store.audit(actor, f"session.{action}", sid, {"session_id": sid, **details})

    # -- lifecycle ------------------------------------------------------------------------
    def create(self, spec: SessionSpec | dict[str, Any], actor: str) -> dict[str, Any]:
        """Validate the spec, check the patient, store the session in state created."""
        s = parse_spec(spec)
        self.store.get_patient(s.patient_id)
        if s.initial_params is not None:
            init = s.initial()
            assert init is not None
            # bounds are the plant's; a sim plant's are known without building it (other
            # plants' bounds are checked when start() builds the plant)
            from sim.params import DEFAULT_BOUNDS

            sim_plant = isinstance(s.plant, SimPlantSpec) and self._factory is make_plant
            if sim_plant and DEFAULT_BOUNDS.violations(init):
                raise InvalidInputError(
                    "initial parameters outside the plant's bounds: "
                    + "; ".join(DEFAULT_BOUNDS.violations(init)),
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
            plant = self._factory(spec.plant, patient, spec.mode, spec.seed)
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
        thread = threading.Thread(target=engine.run, name=f"session-{sid[:8]}", daemon=True)
        with self._lock:
            self._workers[sid] = _Worker(thread, control, plant, engine)
        thread.start()

    def start(self, sid: str, actor: str) -> dict[str, Any]:
        """Start a created session in a worker thread."""
        state = self.store.get_session(sid)["state"]
        if state != "created":
            raise ConflictError(
                f"session {sid!r} is {state}, not created",
                field="state",
                fix="use resume for paused or interrupted sessions",
            )
        self._launch(sid, actor, None)
        self._audit(actor, "start", sid)
        return self.get(sid)

    def pause(self, sid: str, actor: str, timeout_s: float = 30.0) -> dict[str, Any]:
        """Ask the engine to pause after the current update; waits until it has."""
        w = self._require_worker(sid, "pause")
        w.control.set(pause=True, actor=actor)
        self._audit(actor, "pause", sid)
        self._wait_state(sid, ("paused", "stopped", "succeeded", "failed"), timeout_s)
        return self.get(sid)

    def resume(self, sid: str, actor: str) -> dict[str, Any]:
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
                fix="only paused or interrupted sessions resume",
            )
        self._audit(actor, "resume", sid)
        return self.get(sid)

    def stop(self, sid: str, actor: str, timeout_s: float = 30.0) -> dict[str, Any]:
        """Stop after the current walk (no sample from it); waits for the worker to end."""
        w = self._worker(sid)
        if w is None:
            row = self.store.get_session(sid)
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

    def estop(self, sid: str, actor: str) -> dict[str, Any]:
        """Emergency stop: reset the plant to its safe set at once, then end the session."""
        row = self.store.get_session(sid)
        w = self._worker(sid)
        if w is not None:
            w.control.estop = True  # seen by the engine before and after any apply
            w.plant.reset_to_safe()
            w.control.set(actor=actor)
        elif row["state"] in ("succeeded", "stopped", "failed"):
            raise ConflictError(
                f"session {sid!r} already ended ({row['state']})",
                field="state",
                fix="nothing to stop",
            )
        ev = records.event(
            sid, row["update_index"], "estop", "emergency stop: plant reset to the safe set", actor
        )
        with self.store.transaction() as db:
            self.store.add_event(db, ev)
            self.store.set_session(
                db, sid, state="stopped", reason="emergency stop", ended_at=time.time()
            )
        records.publish_event(self.bus, ev)
        self.bus.publish(
            sid,
            {
                "type": "status",
                "state": "stopped",
                "update_index": row["update_index"],
                "reason": "emergency stop",
            },
        )
        self._audit(actor, "estop", sid)
        return self.get(sid)

    def override(self, sid: str, params: ImpedanceParams, actor: str) -> dict[str, Any]:
        """Clinician parameters: bounds-checked here, applied by the engine between updates."""
        w = self._require_worker(sid, "override")
        bad = w.plant.describe().bounds.violations(params)
        if bad:
            raise InvalidInputError(
                "override outside the plant's bounds: " + "; ".join(bad),
                field="params",
                fix="choose values inside the ranges shown",
            )
        w.control.set(override=params, actor=actor)
        self._audit(actor, "override", sid, params=params.to_mapping())
        return self.get(sid)

    def set_approve_mode(self, sid: str, on: bool, actor: str) -> dict[str, Any]:
        w = self._require_worker(sid, "change approve mode of")
        w.control.set(approve_mode=bool(on), actor=actor)
        self._audit(actor, "approve_mode", sid, on=bool(on))
        return self.get(sid)

    def _decide(self, sid: str, decision: str, actor: str) -> dict[str, Any]:
        w = self._require_worker(sid, decision)
        if w.engine.proposed is None or not w.engine.awaiting:
            raise ConflictError(
                f"session {sid!r} has no proposal waiting",
                field="proposed",
                fix="wait for the next proposed update",
            )
        w.control.set(decision=decision, actor=actor)
        self._audit(actor, decision, sid)
        return self.get(sid)

    def approve(self, sid: str, actor: str) -> dict[str, Any]:
        return self._decide(sid, "approve", actor)

    def reject(self, sid: str, actor: str) -> dict[str, Any]:
        return self._decide(sid, "reject", actor)

    # -- queries --------------------------------------------------------------------------
    def get(self, sid: str) -> dict[str, Any]:
        row = self.store.get_session(sid)
        w = self._worker(sid)
        row["live"] = w is not None
        row["proposed"] = None
        proposed = w.engine.proposed if w is not None and w.engine.awaiting else None
        if proposed is not None:  # only once committed and waiting (update_index is its own)
            row["proposed"] = proposed.to_mapping()
        return row

    def list(self, patient_id: str | None = None) -> builtins.list[dict[str, Any]]:
        return self.store.list_sessions(patient_id)

    def _wait_state(self, sid: str, states: tuple[str, ...], timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.store.get_session(sid)["state"] in states or self._worker(sid) is None:
                return
            time.sleep(0.02)

    def wait(self, sid: str, timeout_s: float | None = None) -> dict[str, Any]:
        """Block until the session's worker ends (tests, demo); returns the session."""
        with self._lock:
            w = self._workers.get(sid)
        if w is not None:
            w.thread.join(timeout_s)
        return self.get(sid)

    def shutdown(self, timeout_s: float = 30.0) -> None:
        """End every worker; running sessions become interrupted (resumable)."""
        with self._lock:
            workers = list(self._workers.items())
        for _, w in workers:
            w.control.set(interrupt=True)
        for _, w in workers:
            w.thread.join(timeout_s)
