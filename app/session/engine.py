"""The tuning loop of one session (docs/dev/architecture.md, data flow of one impedance update).

Per update: walk n cycles under the current 12 parameters; average features per phase;
safety reset when a peak error passes the bound; per phase complete the transition
(x, u, g, x') and feed it to the online learner (a policy update every batch); success
bookkeeping (8 of 10); choose the next action, clamp to the plant's bounds; commit everything
in one transaction (app.session.records); publish; only then apply the new parameters.

The engine is the single writer of its session's state, except the clinician's emergency
stop, which the manager writes at once (app.session.manager) while the engine only stands down.

Stops (docs/dev/app.md "Stops"): a plant fault or the knee's own emergency stop latches the plant
(plant.emergency_stop()) and ends the session `estopped`; a failure (a bug, max updates, no
usable cycles) ends it `failed` with a plain plant.stop(); nothing here clears a latch. Every
cycle passes the plausibility gate (plant.plausibility) before features are computed.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from app.bus import Bus
from app.errors import ImplausibleRunError, StorageError, StorageFullError
from app.paramtext import changes_map, changes_text, params_text
from app.session import reach, records
from app.session.control import Control
from app.session.decide import decide, model_edge, model_errors, violating
from app.session.learners import make_learners, model_prior, restore_learners
from app.session.observe import Observation, Targets, observe
from app.session.proposal import approval_message
from app.session.reach import ReachWatch
from app.session.specs import SessionSpec
from app.session.twin import MODEL_MIN_SAMPLES as TWIN_MODEL_MIN_SAMPLES
from app.session.twin import twin_prior
from app.session.variant import PRODUCT, TuningVariant
from app.storage.store import Store
from app.storage.targets import current as stored_target
from plant.plausibility import IMPLAUSIBLE_IN_A_ROW, GateContext, check_cycle
from plant.protocol import Plant
from plant.types import (
    IMPLAUSIBLE,
    EmergencyStopLatchedError,
    GaitCycle,
    ImpedanceParams,
    LinkLostError,
    PlantFaultError,
)
from tuner.normative import load_curve
from tuner.rules import (
    RESET_WINDOW_UPDATES,
    RESETS_FOR_UNSAFE_START,
    back_to_best,
    reset_set_unsafe,
)
from tuner.session_model import SessionModel
from tuner.target import Target

SOUND_RECENT_CYCLES = 24
"""Sound-side cycles an engine keeps for a symmetry target (about 20 s of walking)."""

log = logging.getLogger(__name__)
MAX_BAD_WALKS = 5
KEEPS_WALKING = ("succeeded", "stopped")
"""End states that leave the knee walking on the parameters in force (not its safe set)."""


class PlantClock:
    """The plant's clock against the host's, from plausible cycles only: the host monotonic
    time (s) of the first and last plausible cycle, and the plant time (s) they span."""

    def __init__(self) -> None:
        self.first: tuple[float, float] | None = None  # (plant start s, host s)
        self.last: tuple[float, float] | None = None  # (plant end s, host s)

    def accepted(self, start_s: float, end_s: float, host_s: float) -> None:
        if self.first is None:
            self.first = (start_s, host_s)
        self.last = (end_s, host_s)

    def context(self, gate: GateContext, host_s: float) -> GateContext:
        """The gate's context with the anchor (the first plausible cycle's start), the host
        time since it arrived and the pace (plant s per host s) measured since; None until two
        plausible cycles arrived far enough apart to measure."""
        if self.first is None or self.last is None or self.last[1] - self.first[1] <= 0.05:
            return gate
        pace = (self.last[0] - self.first[0]) / (self.last[1] - self.first[1])
        return replace(gate, anchor_s=self.first[0], elapsed_s=host_s - self.first[1], pace=pace)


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
        period_s: float | None = None,
        variant: TuningVariant = PRODUCT,
    ) -> None:
        self.store, self.bus, self.sid, self.spec = store, bus, session_id, spec
        self.variant = variant  # the research harness's preset; PRODUCT for every clinical session
        self.plant, self.control, self.link_poll_s = plant, control, link_poll_s
        self.started_by = control.actor  # who pressed start (or resume after a crash)
        self.awaiting = False  # a committed proposal waits for approve / reject
        # the state and reason storage refused (a full disk): the manager's view shows them
        self.unstored: dict[str, Any] | None = None
        self.decisions = 0  # approve / reject decisions recorded (the manager waits on it)
        desc = self.desc = plant.describe()
        self.bounds = desc.bounds
        self.knee_safe = desc.safe_params  # what a failure or an e-stop leaves the knee on
        self.knee_held = self.knee_safe  # what the plant reports it holds after the end
        self.gate = GateContext(period_s=period_s, sample_rate_hz=desc.sample_rate_hz)
        self._clock = PlantClock()
        self.implausible_row = 0
        # the next visit starts from what the knee holds (a device's deployed or everyday set);
        # a resumed session keeps the initial set it started on (its snapshot's)
        kept = None if resume is None else resume.get("safe")
        self.safe = (
            spec.initial()
            or (None if kept is None else ImpedanceParams.from_mapping(kept))
            or (plant.holds() if resume is None else None)
            or desc.safe_params
        )
        self.bounds.check(self.safe)
        # where a safety reset returns a phase: the start set, until resets keep coming
        # (tuner.rules.reset_set_unsafe), then the device's declared safe set
        back = None if resume is None else resume.get("reset_set")
        self.reset_set = self.safe if back is None else ImpedanceParams.from_mapping(back)
        self._reset_updates: list[int] = []
        # the best set walked (tuner.rules.back_to_best): cost, params mapping, update index
        self.best: dict[str, Any] | None = None if resume is None else resume.get("best")
        self._costs: list[float] = []  # the session model's cost of each update (inf: reset)
        self.targets = Targets.of(load_curve(spec.target_curve))
        self.normative = self.targets.time  # the curve's extrema; the target is offset from it
        self.target, self.target_revision = Target(), 0
        self.patient_id = store.get_session(session_id)["patient_id"]
        self.approve_mode = spec.approve_mode
        # held while an `approval` message is computed and published (publish_approval)
        self._approval_lock = threading.Lock()
        self._walked: list[GaitCycle] = []  # cycles of the update being walked
        self._walked_ends: list[float] = []  # wall time (Unix s) each was reported
        self._sound: deque[GaitCycle] = deque(maxlen=SOUND_RECENT_CYCLES)
        self._sound_lock = threading.Lock()
        if resume is None:
            self.k = 0
            self.params = self.safe
            self.proposed: ImpedanceParams | None = None
            self.tuners = make_learners(store, spec, self.bounds, variant)
            self.bad_walks = 0
            self.model = SessionModel()
        else:
            self.k = int(resume["k"])
            self.params = ImpedanceParams.from_mapping(resume["params"])
            prop = resume.get("proposed")
            self.proposed = None if prop is None else ImpedanceParams.from_mapping(prop)
            self.approve_mode = bool(resume.get("approve_mode", spec.approve_mode))
            self.tuners = restore_learners(spec, resume["phases"], self.bounds, variant)
            self.bad_walks = int(resume.get("bad_walks", 0))
            m = resume.get("model")
            self.model = SessionModel() if m is None else SessionModel.from_state_dict(m)
        # from the spec, on start and on resume
        self.model.edge = model_edge(self.tuners) if spec.session_model_hinge else None
        self.reach = ReachWatch.of(store, session_id, self.bounds, self.safe)
        self._sync_target(announce=False)
        # the session model judges the phase policies' steps where a population's policy
        # acts (a random or zero one explores, which keeps the model's fit identifiable),
        # on the kinds that say so (StateKind.model_judges_pretrained)
        self.pretrained = any(
            spec.phase(t.name).initial_policy == "pretrained"
            for t in self.tuners
            if t.tune and t.kind.model_judges_pretrained
        )
        # the virtual twin's map of every phase's errors over the 12 parameters
        # (app.session.twin): the model fits and steps from the first updates
        twin = twin_prior(store, spec, self.tuners) if spec.session_model_prior else None
        self.prior_source = "none" if twin is None else "twin"
        if twin is not None:
            self.model.cfg = replace(self.model.cfg, prior_min_samples=TWIN_MODEL_MIN_SAMPLES)
        if resume is None and spec.session_model_prior:  # a resumed model keeps its own
            self.model.prior = twin or model_prior(store, spec, self.tuners, self.bounds)

    # -- state helpers ----------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Everything needed to resume after a crash, stored with each update."""
        return {
            "k": self.k,
            "params": self.params.to_mapping(),
            "proposed": None if self.proposed is None else self.proposed.to_mapping(),
            "approve_mode": self.approve_mode,
            "bad_walks": self.bad_walks,
            "safe": self.safe.to_mapping(),  # the initial (known-safe) set of the session
            "reset_set": self.reset_set.to_mapping(),  # where a safety reset returns a phase
            "best": self.best,  # the best set walked and since when (tuner.rules.back_to_best)
            "phases": {t.name: t.to_state() for t in self.tuners},
            "model": self.model.state_dict(),
            "variant": self.variant.to_json(),
        }

    @property
    def effective_approve_mode(self) -> bool:
        """Approve mode as asked for: a change not yet taken by the loop counts already."""
        asked = self.control.approve_mode
        return self.approve_mode if asked is None else bool(asked)

    def publish_approval(
        self,
        decision: str | None = None,
        actor: str | None = None,
        *,
        change: Callable[[], None] | None = None,
        proposal: bool = True,
    ) -> None:
        """Publish the `approval` message: approve mode as asked for and the proposal waiting
        now (none with proposal=False: a decision on it has been handed over). change() (a
        request to the loop) runs first. Both the worker and the manager's request threads
        publish through here: under one lock, a message is computed and published before the
        next is computed, so the last message every tab gets describes the last state (a
        request thread's message computed before the worker cleared the proposal cannot
        arrive after the worker's own)."""
        with self._approval_lock:
            if change is not None:
                change()
            msg = approval_message(
                self if proposal else None, self.effective_approve_mode, self.k, decision, actor
            )
            self.bus.publish(self.sid, msg)

    def _state(self, state: str, reason: str | None, **extra: Any) -> None:
        """Store and publish the session state; with the storage unusable (full disk) the
        state is still published and the failure logged (the update itself is kept by
        _commit)."""
        if self.control.estop:  # the manager owns the state after an emergency stop
            return
        try:
            records.set_state(self.store, self.sid, state, reason, **extra)
            self.unstored = None
        except StorageError as e:
            log.error("session %s: state %s not stored: %s", self.sid, state, e)
            self.unstored = {"state": state, "reason": reason}  # the session view shows it
        msg: dict[str, Any] = {
            "type": "status", "state": state, "update_index": self.k, "reason": reason
        }  # fmt: skip
        if extra.get("ended"):  # what the plant reports it holds after the end
            msg["knee_params"] = self.knee_held.to_mapping()
        self.bus.publish(self.sid, msg)

    def _finish(self, state: str, reason: str, kind: str, message: str, actor: str) -> str:
        """End the session. Success and the clinician's stop leave the knee walking on the
        parameters in force (Plant.hold: the clinician then chooses what it keeps,
        app.clinic.deploy); a failure, or a plant that cannot hold a set, gets the plain stop
        (the safe set). The event names what the plant reports it holds."""
        held: ImpedanceParams | None = None
        if state in KEEPS_WALKING:
            try:
                held = self.plant.hold(self.params)  # None: the plant cannot keep a set
            except Exception:  # the plant may be gone: it holds what it held
                log.exception("hold failed for session %s", self.sid)
                held = self.plant.holds() or self.knee_safe
        if held is not None:
            self.knee_held = held
            keeps = "the knee keeps walking on"
        else:
            self._plain_stop()
            self.knee_held = self.knee_safe
            keeps = "the knee is on its safe set"
        self._event(
            kind,
            f"{message}; {keeps}: {params_text(self.knee_held)}",
            actor=actor,
            details={"knee_params": self._knee()},
        )
        self._state(state, reason, ended=True)
        return state

    def _knee(self) -> dict[str, dict[str, float]]:
        return self.knee_held.to_mapping()

    def _plain_stop(self) -> None:
        try:
            self.plant.stop()
        except Exception:  # the plant may be gone; nothing more to do
            log.exception("stop failed for session %s", self.sid)

    def _drain_faults(self) -> None:
        """Every fault the plant reported (non-fatal ones too) becomes an event."""
        for f in self.plant.take_faults():
            code, detail, fatal = f.get("code"), f.get("detail"), bool(f.get("fatal"))
            self._event(
                "device_fault",
                f"{'fatal ' if fatal else ''}device fault {code}: {detail}",
                actor="plant",
                details={"code": code, "detail": detail, "fatal": fatal},
            )

    def _latch(self, error: PlantFaultError) -> str:
        """A plant fault or the knee's own emergency stop: latch the plant (the latched stop,
        never a reset) and end the session estopped."""
        self._drain_faults()
        device_side = isinstance(error, EmergencyStopLatchedError)
        reason = "device emergency stop" if device_side else "plant fault"
        try:
            confirmed = bool(self.plant.emergency_stop(f"kneetune: {reason}"))
        except Exception:
            log.exception("emergency_stop failed for session %s", self.sid)
            confirmed = False
        self.knee_held = self.knee_safe
        self._event(
            "estop",
            f"{reason}: {error}; the knee is latched on its safe set until a clinician "
            "releases it"
            + ("" if confirmed else " (latch NOT YET CONFIRMED by the plant)")
            + f"; safe set: {params_text(self.knee_safe)}",
            actor="plant",
            details={"knee_params": self._knee(), "confirmed": confirmed, "source": reason},
        )
        self._state("estopped", reason, ended=True)
        records.publish_safety(self.bus, self.sid, self.plant.is_linked(), True, confirmed)
        return "estopped"

    def _event(
        self,
        kind: str,
        message: str,
        actor: str = "tuner",
        phase: str | None = None,
        details: dict[str, Any] | None = None,
    ) -> None:
        ev = records.event(self.sid, self.k, kind, message, actor, phase, details)
        try:
            with self.store.transaction() as db:
                self.store.add_event(db, ev)
        except StorageError as e:
            log.error("session %s: event %s not stored: %s", self.sid, kind, e)
        records.publish_event(self.bus, ev)

    def _apply(self, params: ImpedanceParams) -> bool:
        """Apply unless an emergency stop came first; False when nothing stays applied.

        The e-stop never waits for this (a device apply can take a round trip): it sets its
        flag and latches the plant at once, and a latched plant refuses any later apply. If
        the flag appears while this apply is under way, the latched stop is sent once more
        after it.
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
            except EmergencyStopLatchedError:
                if self.control.estop:  # the manager's emergency stop came first
                    return False
                raise
            if self.control.estop:  # the plant latched after this apply: it refuses the rest
                self.plant.emergency_stop("clinician emergency stop")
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
        except PlantFaultError as e:
            if self.control.estop:
                return self._end()
            log.warning("session %s: plant fault: %s", self.sid, e)
            return self._latch(e)
        except Exception as e:  # a bug or an unexpected error: plain stop, keep data
            log.exception("session %s failed", self.sid)
            if self.control.estop:
                return self._end()
            return self._finish(
                "failed",
                f"error: {type(e).__name__}",
                "failed",
                f"session failed: {type(e).__name__}: {e}",
                "system",
            )

    def _run(self) -> str:
        resumed = self.k > 0
        if self.plant.is_latched():  # latched before this session: only a release clears it
            raise EmergencyStopLatchedError(
                "the knee was already latched in emergency stop when the session started"
            )
        self._state("running", None, started=True)
        records.publish_safety(self.bus, self.sid, self.plant.is_linked(), False, None)
        self._event(
            "resumed_after_crash" if resumed else "started",
            f"tuning {'resumed at update ' + str(self.k) if resumed else 'started'} on "
            + params_text(self.params),
            actor=self.started_by,
            details={"knee_params": self.params.to_mapping(), "plant_kind": self.desc.kind,
                     "capabilities": list(self.desc.capabilities)},
        )  # fmt: skip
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
                return self._finish(
                    "failed",
                    "max updates reached",
                    "failed",
                    f"{self.k} updates without success",
                    "system",
                )
            try:
                cycles, ends = self._walk()
            except LinkLostError as e:
                self._link_lost(str(e))
                continue
            except ImplausibleRunError as e:
                end = self._hold_pause(None, reason=e.message)
                if end:
                    return end
                continue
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
            try:
                got = self.plant.walk(1)
            finally:
                self._drain_faults()
            for c in got:
                t_end = time.time()
                if self._gate(c, t_end):
                    self._walked.append(c)
                    if c.ok and c.sound_knee_angle_deg is not None:
                        with self._sound_lock:
                            self._sound.append(c)
                    self._walked_ends.append(t_end)
                    records.publish_cycle(self.bus, self.sid, self.k + 1, c, t_end)
            if not got:
                break
        cycles, ends = self._walked, self._walked_ends
        self._walked, self._walked_ends = [], []
        return cycles, ends

    def recent_sound_cycles(self) -> list[GaitCycle]:
        """The last SOUND_RECENT_CYCLES unflagged cycles that carry sound-side data, oldest
        first (any thread; empty when the plant does not sense the sound leg)."""
        with self._sound_lock:
            return list(self._sound)

    def _gate(self, c: GaitCycle, t_end: float) -> bool:
        """The plausibility gate: True when c may be used. An implausible cycle is stored at
        once, flagged, with an event giving the reasons; it never reaches features or a
        learner. IMPLAUSIBLE_IN_A_ROW of them in a row raise ImplausibleRunError."""
        now_s = time.monotonic()
        reasons = check_cycle(c, self._clock.context(self.gate, now_s))
        if not reasons:  # only a plausible cycle becomes the next one's reference
            self.implausible_row = 0
            self.gate = replace(self.gate, prev_end_s=float(c.t_s[-1]))
            self._clock.accepted(float(c.t_s[0]), float(c.t_s[-1]), now_s)
            return True
        self.implausible_row += 1
        flagged = records.flag_cycle(c, IMPLAUSIBLE)
        records.store_cycle(self.store, self.sid, self.k + 1, flagged, t_end)
        self._event(
            "implausible_cycle",
            f"implausible gait cycle {c.index} ignored: {'; '.join(reasons)}",
            actor="plant",
            details={"cycle_index": int(c.index), "reasons": reasons},
        )
        if self.implausible_row >= IMPLAUSIBLE_IN_A_ROW:
            self.implausible_row = 0
            self._walked, self._walked_ends = [], []
            raise ImplausibleRunError(
                f"{IMPLAUSIBLE_IN_A_ROW} implausible gait cycles in a row: {reasons[0]}"
            )
        return False

    def _end(self) -> str:
        """Stand down after stop, emergency stop or shutdown."""
        c = self.control
        if c.estop:  # the manager latched the plant, wrote state + event and keeps the plant
            return "estopped"
        if c.interrupt:
            self._state("interrupted", "server shutdown")
            self._plain_stop()
            return "interrupted"
        return self._finish("stopped", "clinician stop", "stopped", "session stopped", c.actor)

    def _checkpoint(self) -> str | None:
        """Between updates: stop, pause, override, approve-mode changes."""
        c = self.control
        if c.ending:
            return self._end()
        approve_mode = c.take("approve_mode")
        if approve_mode is not None:
            self.approve_mode = bool(approve_mode)
        override = c.take("override")
        if override is not None:
            self._override(override, c.actor)
        if c.pause:
            return self._hold_pause(None)
        return None

    def _hold_pause(self, resume_reason: str | None, reason: str | None = None) -> str | None:
        """Paused by the clinician (or by the gate, with its reason): wait (overrides still
        apply, faults are reported) until resume or stop."""
        c = self.control
        if reason is not None:
            c.set(pause=True)
            self._event("paused", f"tuning paused: {reason}", actor="system")
            self._state("paused", reason)
        else:
            self._event("paused", "tuning paused", actor=c.actor)
            self._state("paused", "clinician pause")
        while c.pause and not c.ending:
            c.wait(0.2)
            self._drain_faults()
            override = c.take("override")
            if override is not None:
                self._override(override, c.actor)
        if c.ending:
            return self._end()
        self._event("resumed", "tuning resumed", actor=c.actor)
        self._state("running", resume_reason)
        return None

    def _override(self, params: ImpedanceParams, actor: str, replaced: bool = False) -> None:
        self.bounds.check(params)
        before = self.params
        if not self._apply(params):
            return
        self.params = params
        self.model.pending = None  # a proposed model step, if any, was not walked
        for t in self.tuners:
            if t.pending is not None:  # the next transition is not the learner's action
                t.pending.usable = t.pending.on_policy = False
        self._event(
            "override",
            "parameters set by clinician"
            + (" (replaces the proposal that was waiting)" if replaced else "")
            + f": {changes_text(before, params)}",
            actor=actor,
            details={"params": params.to_mapping(), "changed": changes_map(before, params)},
        )
        records.save_engine(self.store, self.sid, self.snapshot())

    def _link_lost(self, message: str, reapply: bool = True) -> bool:
        """Pause until the plant's link is back (True) or the session ends (False)."""
        self._event("link_lost", f"link lost: {message}", actor="plant")
        self._state("paused", "link lost")
        records.publish_safety(self.bus, self.sid, False, self.plant.is_latched(), None)
        while not self.control.ending and not self.plant.is_linked():
            self.control.wait(self.link_poll_s)
        if self.control.ending:
            return False
        self._drain_faults()
        if self.plant.is_latched():  # latched on the knee while the link was down
            raise EmergencyStopLatchedError("the knee was latched while the link was down")
        self.gate = replace(self.gate, prev_end_s=None)  # the device may have rebooted
        self._clock = PlantClock()
        self._event(
            "link_restored",
            f"link restored; parameters re-applied: {params_text(self.params)}",
            actor="plant",
        )
        self._state("running", None)
        records.publish_safety(self.bus, self.sid, True, False, None)
        return self._apply(self.params) if reapply else True

    # -- one impedance update ---------------------------------------------------------------
    def _sync_target(self, announce: bool = True) -> None:
        """Take the session's latest target revision (app.storage.targets): the features
        are compared with it and the phases' tolerances are its own from this update on."""
        target, rev = stored_target(self.store, self.sid)
        if rev == self.target_revision:
            return
        self.target, self.target_revision = target, rev
        self.targets = Targets(target.absolute(self.normative), self.targets.curve)
        for t, tol in zip(self.tuners, target.tolerances(), strict=True):
            t.tolerance = tol
        if announce:
            self._event(
                "target_changed",
                f"target revision {rev} in force from update {self.k + 1}",
                actor="system",
                details={"revision": rev, "target": target.to_mapping()},
            )

    def _update(self, cycles: list[GaitCycle], ends: list[float]) -> str | None:
        self._sync_target()
        walked = self.params
        obs = observe(cycles, self.targets, self.variant.timing)
        if obs is None:
            self.bad_walks += 1
            self._event(
                "fault",
                f"no usable gait cycle in {len(cycles)} walked",
                actor="plant",
                details={"flags": [sorted(c.flags) for c in cycles]},
            )
            if self.bad_walks >= MAX_BAD_WALKS:
                return self._finish(
                    "failed",
                    "no usable gait cycles",
                    "failed",
                    f"{MAX_BAD_WALKS} walks without a usable gait cycle",
                    "system",
                )
            return None
        self.bad_walks = 0
        self.k += 1
        if self.control.approve_mode is not None:  # a change that came during the walk
            self.approve_mode, self.control.approve_mode = bool(self.control.approve_mode), None
        step = self._decide(obs)
        step.target_revision = self.target_revision
        found = self.reach.observe(walked, obs, self.target, self.target_revision, self.tuners)
        if found is not None:
            step.reach = (reach.message(found), reach.details(found, self.k, self.target_revision))
        snapshot = self.snapshot()
        end = self._commit(
            lambda: records.commit_update(
                self.store,
                self.sid,
                self.patient_id,
                self.spec,
                self.k,
                step,
                cycles,
                snapshot,
                ends,
            )
        )
        if end:
            return end
        records.publish_update(self.bus, self.sid, self.k, step)
        if all(t.success for t in self.tuners if t.tune):
            return self._finish(
                "succeeded",
                f"success after {self.k} updates",
                "succeeded",
                f"all tuned phases succeeded after {self.k} updates",
                "tuner",
            )
        if self.proposed is not None:
            return self._await_approval()
        self._apply(self.params)
        return None

    def _commit(self, write: Callable[[], None]) -> str | None:
        """Run one commit (a single transaction, so retrying it is safe). On a full disk the
        session pauses with reason "storage full", keeping the update in memory; each resume
        retries the commit, so nothing is lost once space is back. None once committed, the
        end state if the session ends while waiting."""
        while True:
            try:
                write()
                return None
            except StorageFullError as e:
                log.error("session %s: update %d not stored: %s", self.sid, self.k, e)
                c = self.control
                c.set(pause=True)  # resume (the manager) clears it
                self._event("storage_full", f"{e.message}; {e.fix}", actor="system")
                self._state("paused", "storage full")
                while c.pause and not c.ending:
                    c.wait(0.2)
                if c.ending:
                    return self._end()
                self._state("running", "retrying the commit after storage full")

    def _decide(self, obs: Observation) -> records.Step:
        """Decide the update, then apply its outcome to the engine."""
        violated, note = self._watch_resets(obs)
        back = self._watch_best(obs, violated)
        step = decide(
            obs,
            self.tuners,
            params=self.params,
            safe=self.reset_set,
            bounds=self.bounds,
            safety_bound_deg=self.spec.safety_bound_deg,
            approve_mode=self.approve_mode,
            safety_reset=self.variant.safety_reset,
            peak_offset_deg=[p.peak_offset_deg for p in self.target.phases],
            model=self.model,
            model_every=self.spec.session_model_every,
            model_gate=self.spec.session_model_gate and self.pretrained,
            back_to=back,
        )
        assert step.params is not None
        if note:
            step.events = [
                (kind, ph, f"{msg}; {note}" if kind == "safety_reset" else msg)
                for kind, ph, msg in step.events
            ]
        if step.model is not None and self.prior_source == "twin":
            step.model["prior_source"] = "twin"
        self.params = step.params
        if step.proposed is not None:
            self.proposed = step.proposed
        return step

    def _watch_resets(self, obs: Observation) -> tuple[bool, str]:
        """Count this update's safety reset; when resets keep coming from the start set
        (tuner.rules.reset_set_unsafe), later resets return to the device's declared safe
        set instead. (whether a peak broke the safety bound, the note for the reset message:
        "" when nothing changed)."""
        off = [p.peak_offset_deg for p in self.target.phases]
        if not violating(obs, self.spec.safety_bound_deg, off):
            return False, ""
        self._reset_updates.append(self.k)
        declared = self.desc.safe_params
        if self.reset_set == declared or not reset_set_unsafe(self._reset_updates, self.k):
            return True, ""
        self.reset_set, self._reset_updates = declared, []
        return True, (
            f"{RESETS_FOR_UNSAFE_START} safety resets in {RESET_WINDOW_UPDATES} updates: the "
            "session's start set does not keep this knee within the safety bound, so safety "
            "resets return to the device's declared safe set from now on"
        )

    def _watch_best(
        self, obs: Observation, violated: bool
    ) -> tuple[ImpedanceParams, dict[str, float | None]] | None:
        """Track the best set walked (the session model's cost of every phase's errors,
        SessionModel.cost); that set and why, when the session drifted away from it
        (tuner.rules.back_to_best), else None."""
        y = model_errors(obs, self.tuners)
        cost = float(self.model.cost(y)) if np.all(np.isfinite(y)) else float("inf")
        cost = float("inf") if violated else cost
        self._costs.append(cost)
        del self._costs[:-RESET_WINDOW_UPDATES]
        best = self.best
        if np.isfinite(cost) and (best is None or cost < float(best["cost"])):
            self.best = {"cost": cost, "params": self.params.to_mapping(), "update": self.k,
                         "since": self.k}  # fmt: skip
            return None
        if best is None or not self.spec.return_to_best:
            return None
        if not back_to_best(self._costs, float(best["cost"]), self.k - int(best["since"])):
            return None
        best["since"] = self.k  # the next return waits as long again
        recent = float(np.median(self._costs))
        why: dict[str, float | None] = {
            "best_update": float(best["update"]),
            "best_cost": float(best["cost"]),
            # null: most of the recent updates broke the safety bound
            "recent_cost": recent if np.isfinite(recent) else None,
        }
        return ImpedanceParams.from_mapping(best["params"]), why

    def _await_approval(self) -> str | None:
        """Approve mode: hold the proposal until approve, reject or stop."""
        self.awaiting = True
        self.publish_approval()
        try:
            return self._hold_for_decision()
        finally:
            self.awaiting = False

    def _hold_for_decision(self) -> str | None:
        c = self.control
        self._state("running", "awaiting approval")
        auto = False
        while c.decision is None and not c.ending and c.override is None:
            if c.approve_mode is False:  # turned off before this proposal reached anyone
                auto = True
                break
            c.wait(0.2)
            self._drain_faults()
            if c.pause:
                end = self._hold_pause("awaiting approval")
                if end:
                    return end
        if c.ending:
            return self._end()
        if c.decision is None and not auto:
            override = c.take("override")
            if override is not None:  # replaces the proposal at once
                self.proposed = None
                self._override(override, c.actor, replaced=True)
                records.approve_update(self.store, self.sid, self.k, self.params, self.snapshot())
                self.publish_approval(None, c.actor, proposal=False)
                self._state("running", None)
                return None
        taken = c.take("decision")
        decision = "approve" if auto else taken
        edited = c.take("approved_params")
        mode = c.take("approve_mode")
        if mode is not None:
            self.approve_mode = bool(mode)
        assert self.proposed is not None
        proposed = self.proposed
        if decision == "approve":
            before = self.params
            approved = self.proposed if edited is None else edited
            if edited is not None:
                self._mark_off_policy(approved)
            self.params, self.proposed = approved, None
            snapshot = self.snapshot()
            end = self._commit(
                lambda: records.approve_update(self.store, self.sid, self.k, approved, snapshot)
            )
            if end:
                return end
            if auto:
                msg = "proposed parameters applied: approve mode was turned off"
            elif edited is not None:
                msg = "proposed parameters applied as edited by the clinician"
            else:
                msg = "proposed parameters applied"
            details: dict[str, Any] = {
                "params": approved.to_mapping(),
                "changed": changes_map(before, approved),
            }
            if edited is not None:
                details["proposed"] = proposed.to_mapping()
            self._event(
                "approved", f"{msg}: {changes_text(before, approved)}", actor=c.actor,
                details=details,
            )  # fmt: skip
            if not self._apply(approved):
                return self._end()
        else:
            self._mark_off_policy(self.params)
            self._event(
                "rejected",
                "proposed parameters rejected; no value changed, the knee keeps "
                + params_text(self.params),
                actor=c.actor,
                details={"params": self.params.to_mapping(), "proposed": proposed.to_mapping()},
            )
        self.proposed = None
        records.save_engine(self.store, self.sid, self.snapshot())
        self.publish_approval(decision, c.actor, proposal=False)
        self._state("running", None)
        self.decisions += 1
        return None

    def _mark_off_policy(self, applied: ImpedanceParams) -> None:
        """The clinician chose the parameters (reject keeps them, edit changes the proposal):
        the pending transitions get the action that really happened, usable offline but not
        the learner's own (never fed back online)."""
        from tuner.costs import delta_to_action

        self.model.pending = None  # the model's step was not walked as proposed: not judged
        cur, new = self.params.to_array(), applied.to_array()
        for i, t in enumerate(self.tuners):
            if t.pending is not None:
                u = np.asarray(delta_to_action(new[i] - cur[i], t.scaling))
                t.pending.u = u.tolist()
                t.pending.g = t.cost(np.asarray(t.pending.x), u)
                t.pending.on_policy = False
