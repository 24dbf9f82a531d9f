"""The tuning loop of one session (ARCHITECTURE.md, data flow of one impedance update).

Per update: walk n cycles under the current 12 parameters; average features per phase;
safety reset when a peak error passes the bound; per phase complete the transition
(x, u, g, x') and feed it to the online learner (a policy update every batch); success
bookkeeping (8 of 10); choose the next action, clamp to the plant's bounds; commit everything
in one transaction (app.session.records); publish; only then apply the new parameters.

The engine is the single writer of its session's state, except the emergency stop, which
the manager writes at once (app.session.manager) while the engine only stands down.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from app.bus import Bus
from app.session import records
from app.session.control import Control
from app.session.decide import decide
from app.session.learners import make_learners, restore_learners
from app.session.observe import Observation, Targets, observe
from app.session.specs import SessionSpec
from app.storage.store import Store
from plant.protocol import Plant, is_linked
from plant.types import (
    GaitCycle,
    ImpedanceParams,
    LinkLostError,
    PlantFaultError,
)
from tuner.normative import load_curve

log = logging.getLogger(__name__)
MAX_BAD_WALKS = 5


class SessionEngine:
    """Runs one session on one plant until success, the update limit, stop or failure."""

    def __init__(
        self,
        store: Store,
        bus: Bus,
        session_id: str,
        spec: SessionSpec,
        plant: Plant,
        control: Control,
        link_poll_s: float = 0.5,
        resume: dict[str, Any] | None = None,
    ) -> None:
        self.store, self.bus, self.sid, self.spec = store, bus, session_id, spec
        self.plant, self.control, self.link_poll_s = plant, control, link_poll_s
        self.started_by = control.actor  # who pressed start (or resume after a crash)
        self.awaiting = False  # a committed proposal waits for approve / reject
        desc = plant.describe()
        self.bounds = desc.bounds
        self.safe = spec.initial() or desc.safe_params
        self.bounds.check(self.safe)
        self.targets = Targets.of(load_curve(spec.target_curve))
        self.patient_id = store.get_session(session_id)["patient_id"]
        self.approve_mode = spec.approve_mode
        self._walked: list[GaitCycle] = []  # cycles of the update being walked
        self._walked_ends: list[float] = []  # wall time (Unix s) each was reported
        if resume is None:
            self.k = 0
            self.params = self.safe
            self.proposed: ImpedanceParams | None = None
            self.tuners, self.rngs = make_learners(store, spec, self.bounds)
            self.bad_walks = 0
        else:
            self.k = int(resume["k"])
            self.params = ImpedanceParams.from_mapping(resume["params"])
            prop = resume.get("proposed")
            self.proposed = None if prop is None else ImpedanceParams.from_mapping(prop)
            self.approve_mode = bool(resume.get("approve_mode", spec.approve_mode))
            self.tuners, self.rngs = restore_learners(spec, resume["phases"], self.bounds)
            self.bad_walks = int(resume.get("bad_walks", 0))

    # -- state helpers ----------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Everything needed to resume after a crash, stored with each update."""
        return {
            "k": self.k,
            "params": self.params.to_mapping(),
            "proposed": None if self.proposed is None else self.proposed.to_mapping(),
            "approve_mode": self.approve_mode,
            "bad_walks": self.bad_walks,
            "phases": {t.name: t.to_state(self.rngs.get(t.name)) for t in self.tuners},
        }

    def _state(self, state: str, reason: str | None, **extra: Any) -> None:
        if self.control.estop:  # the manager owns the state after an emergency stop
            return
        records.set_state(self.store, self.sid, state, reason, **extra)
        self.bus.publish(
            self.sid, {"type": "status", "state": state, "update_index": self.k, "reason": reason}
        )

    def _event(
        self,
        kind: str,
        message: str,
        actor: str = "tuner",
        phase: str | None = None,
        details: dict[str, Any] | None = None,
    ) -> None:
        ev = records.event(self.sid, self.k, kind, message, actor, phase, details)
        with self.store.transaction() as db:
            self.store.add_event(db, ev)
        records.publish_event(self.bus, ev)

    def _apply(self, params: ImpedanceParams) -> bool:
        """Apply unless an emergency stop came first; False when nothing stays applied.

        The e-stop never waits for this (a device apply can take a round trip): it sets its
        flag and resets the plant at once. If the flag appears while this apply is under
        way, the reset may have come first, so the safe set is applied once more after it.
        A lost link pauses the session here like a lost walk does (app.session.engine._link_lost).
        """
        if params != self.params:  # cycles walked under other parameters are not this update's
            self._walked, self._walked_ends = [], []
        while True:
            if self.control.estop:
                return False
            try:
                self.plant.apply(params)
            except LinkLostError as e:
                if not self._link_lost(str(e), reapply=False):
                    return False
                continue
            if self.control.estop:
                self._safe_reset()
                return False
            return True

    # -- the loop -----------------------------------------------------------------------
    def run(self) -> str:
        """Run to an end state; returns it. Never raises (failures end the session)."""
        try:
            return self._run_safely()
        finally:
            self.store.release()

    def _run_safely(self) -> str:
        try:
            return self._run()
        except Exception as e:  # a bug or an unexpected plant error: fail safe, keep data
            log.exception("session %s failed", self.sid)
            self._safe_reset()
            self._event("failed", f"session failed: {type(e).__name__}: {e}", actor="system")
            self._state("failed", f"error: {type(e).__name__}")
            self.plant.stop()
            return "failed"

    def _safe_reset(self) -> None:
        try:
            self.plant.reset_to_safe()
        except Exception:  # the plant may be gone; nothing more to do
            log.exception("reset_to_safe failed for session %s", self.sid)

    def _run(self) -> str:
        resumed = self.k > 0
        self._state("running", None, started=True)
        self._event(
            "resumed_after_crash" if resumed else "started",
            f"tuning {'resumed at update ' + str(self.k) if resumed else 'started'}",
            actor=self.started_by,
        )
        if not self._apply(self.params):
            return self._end()
        if self.proposed is not None:
            end = self._await_approval()
            if end:
                return end
        while True:
            end = self._checkpoint()
            if end:
                return end
            if self.k >= self.spec.max_updates:
                self._event("failed", f"{self.k} updates without success", actor="system")
                self._state("failed", "max updates reached", ended=True)
                self.plant.stop()
                return "failed"
            try:
                cycles, ends = self._walk()
            except LinkLostError as e:
                self._link_lost(str(e))
                continue
            except PlantFaultError as e:
                self._safe_reset()
                self._event("fault", f"plant fault: {e}", actor="plant")
                self._state("failed", "plant fault", ended=True)
                self.plant.stop()
                return "failed"
            if self.control.ending:
                continue  # a walk cut short by stop: no sample is formed from it
            end = self._update(cycles, ends)
            if end:
                return end

    def _walk(self) -> tuple[list[GaitCycle], list[float]]:
        """Walk one update's cycles one at a time and publish each as soon as it ends, so a
        viewer sees it at once. Cycles walked before a lost link are kept for the retry (the
        same parameters are re-applied); a walk cut short by stop returns what it has."""
        while len(self._walked) < self.spec.cycles_per_update and not self.control.ending:
            got = self.plant.walk(1)
            for c in got:
                t_end = time.time()
                self._walked.append(c)
                self._walked_ends.append(t_end)
                records.publish_cycle(self.bus, self.sid, self.k + 1, c, t_end)
            if not got:
                break
        cycles, ends = self._walked, self._walked_ends
        self._walked, self._walked_ends = [], []
        return cycles, ends

    def _end(self) -> str:
        """Stand down after stop, emergency stop or shutdown."""
        c = self.control
        if c.estop:  # the manager already reset the plant and wrote state + event
            self._safe_reset()
            self.plant.stop()
            return "stopped"
        if c.interrupt:
            self._state("interrupted", "server shutdown")
            self.plant.stop()
            return "interrupted"
        self._event("stopped", "session stopped", actor=c.actor)
        self._state("stopped", "clinician stop", ended=True)
        self.plant.stop()
        return "stopped"

    def _checkpoint(self) -> str | None:
        """Between updates: stop, pause, override, approve-mode changes."""
        c = self.control
        if c.ending:
            return self._end()
        if c.approve_mode is not None:
            self.approve_mode, c.approve_mode = bool(c.approve_mode), None
        if c.override is not None:
            self._override(c.override, c.actor)
            c.override = None
        if c.pause:
            return self._hold_pause(None)
        return None

    def _hold_pause(self, resume_reason: str | None) -> str | None:
        """Paused by the clinician: wait (overrides still apply) until resume or stop."""
        c = self.control
        self._event("paused", "tuning paused", actor=c.actor)
        self._state("paused", "clinician pause")
        while c.pause and not c.ending:
            c.wait(0.2)
            if c.override is not None:
                self._override(c.override, c.actor)
                c.override = None
        if c.ending:
            return self._end()
        self._event("resumed", "tuning resumed", actor=c.actor)
        self._state("running", resume_reason)
        return None

    def _override(self, params: ImpedanceParams, actor: str) -> None:
        self.bounds.check(params)
        if not self._apply(params):
            return
        self.params = params
        for t in self.tuners:
            if t.pending is not None:  # the next transition is not the learner's action
                t.pending.usable = t.pending.on_policy = False
        self._event(
            "override",
            "parameters set by clinician",
            actor=actor,
            details={"params": params.to_mapping()},
        )
        records.save_engine(self.store, self.sid, self.snapshot())

    def _link_lost(self, message: str, reapply: bool = True) -> bool:
        """Pause until the plant's link is back (True) or the session ends (False)."""
        self._event("link_lost", f"link lost: {message}", actor="plant")
        self._state("paused", "link lost")
        while not self.control.ending and not is_linked(self.plant):
            self.control.wait(self.link_poll_s)
        if self.control.ending:
            return False
        self._event("link_restored", "link restored; parameters re-applied", actor="plant")
        self._state("running", None)
        return self._apply(self.params) if reapply else True

    # -- one impedance update ---------------------------------------------------------------
    def _update(self, cycles: list[GaitCycle], ends: list[float]) -> str | None:
        obs = observe(cycles, self.targets, self.spec.timing)
        if obs is None:
            self.bad_walks += 1
            self._event(
                "fault",
                f"no usable gait cycle in {len(cycles)} walked",
                actor="plant",
                details={"flags": [sorted(c.flags) for c in cycles]},
            )
            if self.bad_walks >= MAX_BAD_WALKS:
                self._safe_reset()
                self._state("failed", "no usable gait cycles", ended=True)
                self.plant.stop()
                return "failed"
            return None
        self.bad_walks = 0
        self.k += 1
        step = self._decide(obs)
        records.commit_update(
            self.store,
            self.sid,
            self.patient_id,
            self.spec,
            self.k,
            step,
            cycles,
            self.snapshot(),
            ends,
        )
        records.publish_update(self.bus, self.sid, self.k, step)
        if all(t.success for t in self.tuners if t.tune):
            self._event("succeeded", f"all tuned phases succeeded after {self.k} updates")
            self._state("succeeded", f"success after {self.k} updates", ended=True)
            self.plant.stop()
            return "succeeded"
        if self.proposed is not None:
            return self._await_approval()
        self._apply(self.params)
        return None

    def _decide(self, obs: Observation) -> records.Step:
        return decide(self, obs)

    def _await_approval(self) -> str | None:
        """Approve mode: hold the proposal until approve, reject or stop."""
        self.awaiting = True
        try:
            return self._hold_for_decision()
        finally:
            self.awaiting = False

    def _hold_for_decision(self) -> str | None:
        c = self.control
        self._state("running", "awaiting approval")
        while c.decision is None and not c.ending:
            c.wait(0.2)
            if c.pause:
                end = self._hold_pause("awaiting approval")
                if end:
                    return end
        if c.ending:
            return self._end()
        decision, c.decision = c.decision, None
        assert self.proposed is not None
        if decision == "approve":
            approved, self.params, self.proposed = self.proposed, self.proposed, None
            records.approve_update(self.store, self.sid, self.k, approved, self.snapshot())
            self._event("approved", "proposed parameters applied", actor=c.actor)
            if not self._apply(approved):
                return self._end()
        else:
            for t in self.tuners:
                if t.pending is not None:
                    t.pending.u = [0.0, 0.0, 0.0]
                    t.pending.g = t.cost(np.asarray(t.pending.x), np.zeros(3))
                    t.pending.on_policy = False  # u = 0 really happened: usable offline
            self._event(
                "rejected", "proposed parameters rejected; kept the current ones", actor=c.actor
            )
        self.proposed = None
        records.save_engine(self.store, self.sid, self.snapshot())
        self._state("running", None)
        return None
