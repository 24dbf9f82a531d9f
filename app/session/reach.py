"""The session side of the out-of-reach diagnosis (tuner.reach; docs/research/tuning.md, "Out of
reach").

The engine hands every update to ReachWatch.observe: the parameters the update was walked
under and its measured peak angles and times. After each update from tuner.reach.MIN_SAMPLES
on, the watch runs the diagnosis on the phases still being tuned with time features; a
(phase, feature) found out of reach at CONFIRM_UPDATES updates in a row is reported once, as
an `out_of_reach` event whose details name the phase, the feature, the target, the nearest
achievable value and the likely cause. The clinician then accepts the achievable value as the
target (accept_achievable: a new target revision, audited) or stops the session. The watch
only reads: the tuner acts exactly as it would without it.

A new target revision starts the watch's confirmation again (the old target's report does
not speak of the new one). On resume after a crash the samples are rebuilt from the stored
updates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.errors import ConflictError
from app.session.observe import Observation
from app.session.phase_tuner import PhaseTuner
from app.storage import targets as stored_targets
from app.storage.store import Store
from plant.types import PHASES, ImpedanceParams, ParamBounds
from tuner.normative import load_curve, target_time_features
from tuner.reach import Diagnosis, diagnose
from tuner.target import CLINICAL_LIMITS, Target

CONFIRM_UPDATES = 3
"""Consecutive updates the same (phase, feature) must be out of reach before it is reported."""
_UNIT = {"peak": "deg", "timing": "% of the cycle"}


def _scale(feature: str) -> float:
    return 100.0 if feature == "timing" else 1.0  # timing is reported in % of the cycle


def details(d: Diagnosis, k: int, revision: int) -> dict[str, Any]:
    """The JSON of an out_of_reach event: what is out of reach (timing in % of the cycle,
    peaks in deg), the cause and the clinician's two choices."""
    return {
        "diagnosed_at_update": k,
        "target_revision": revision,
        "unreachable": [
            {
                "phase": b.phase,
                "feature": b.feature,
                "target": _scale(b.feature) * b.target,
                "achievable": _scale(b.feature) * b.achievable,
                "tolerance": _scale(b.feature) * b.tolerance,
                "unit": _UNIT[b.feature],
                "direction": b.direction,
            }
            for b in d.blocked
        ],
        "cause": d.cause,
        "explanation": d.explanation,
        "choices": ["accept_achievable", "stop"],
    }


def message(d: Diagnosis) -> str:
    parts = []
    for b in d.blocked:
        s, u = _scale(b.feature), _UNIT[b.feature]
        parts.append(
            f"{b.phase} {b.feature} (target {s * b.target:.1f} {u}, nearest achievable "
            f"{s * b.achievable:.1f} {u})"
        )
    return (
        f"out of reach: {'; '.join(parts)}. Likely cause: {d.explanation}. Accept the "
        "achievable value as the target, or stop the session"
    )


@dataclass
class ReachWatch:
    """Samples of one session and the diagnosis state (see the module docstring)."""

    lower: np.ndarray
    upper: np.ndarray
    params: list[np.ndarray] = field(default_factory=list)
    peaks: list[np.ndarray] = field(default_factory=list)
    times: list[np.ndarray] = field(default_factory=list)
    streak: dict[tuple[str, str], int] = field(default_factory=dict)
    streak_revision: int = 0  # the target revision the streak counts for
    reported_revision: int | None = None

    @classmethod
    def of(cls, store: Store, sid: str, bounds: ParamBounds, start: ImpedanceParams) -> ReachWatch:
        lo, hi = bounds.arrays()
        w = cls(np.asarray(lo, dtype=np.float64).ravel(), np.asarray(hi, dtype=np.float64).ravel())
        walked = start.to_array().ravel()
        for r in store.rows(
            "SELECT phases_json, params_json FROM impedance_updates WHERE session_id = ? "
            "ORDER BY update_index",
            (sid,),
        ):
            ph = r["phases"]
            w._add(
                walked,
                [ph[p]["peak_angle_deg"] for p in PHASES],
                [ph[p]["peak_time_pct"] / 100.0 for p in PHASES],
            )
            walked = ImpedanceParams.from_mapping(r["params"]).to_array().ravel()
        done = latest(store, sid)
        if done is not None:
            w.reported_revision = int(done.get("target_revision", 0))
        return w

    def _add(
        self,
        params: np.ndarray,
        peaks: Sequence[float] | np.ndarray,
        times: Sequence[float] | np.ndarray,
    ) -> None:
        self.params.append(np.asarray(params, dtype=np.float64))
        self.peaks.append(np.asarray(peaks, dtype=np.float64))
        self.times.append(np.asarray(times, dtype=np.float64))

    def observe(
        self,
        walked: ImpedanceParams,
        obs: Observation,
        target: Target,
        revision: int,
        tuners: Sequence[PhaseTuner],
    ) -> Diagnosis | None:
        """Record one update; the diagnosis when it is to be reported now, else None."""
        self._add(
            walked.to_array().ravel(), obs.features.peak_angle_deg, obs.features.peak_time_frac
        )
        if self.reported_revision == revision:
            return None
        phases = [
            i for i, t in enumerate(tuners) if t.tune and t.kind.peak_timing and not t.success
        ]
        if not phases:
            return None
        absolute = (
            obs.features.peak_angle_deg - obs.peak_error_deg,
            (obs.features.peak_time_frac - obs.time_error_frac),
        )
        d = diagnose(
            np.array(self.params),
            np.array(self.peaks),
            np.array(self.times),
            absolute[0],
            absolute[1],
            target.tolerances(),
            self.lower,
            self.upper,
            phases,
        )
        keys = set() if d is None else {(b.phase, b.feature) for b in d.blocked}
        if revision != self.streak_revision:  # a new target: its own confirmation
            self.streak, self.streak_revision = {}, revision
        self.streak = {key: self.streak.get(key, 0) + 1 for key in keys}
        if d is None or min(self.streak.values()) < CONFIRM_UPDATES:
            return None
        self.reported_revision = revision
        return d


def latest(store: Store, sid: str) -> dict[str, Any] | None:
    """The details of the session's latest out_of_reach event, None when there is none."""
    rows = store.rows(
        "SELECT details_json FROM events WHERE session_id = ? AND kind = 'out_of_reach' "
        "ORDER BY id DESC LIMIT 1",
        (sid,),
    )
    return rows[0]["details"] if rows else None


def accept_achievable(store: Store, sid: str, author: str, reason: str) -> dict[str, Any]:
    """The clinician accepts the nearest achievable values of the latest diagnosis as the
    target: a new target revision (source "achievable", audited). An achievable value
    beyond the clinical limits is taken at the limit, and the reason says so."""
    found = latest(store, sid)
    if found is None:
        raise ConflictError(
            f"session {sid!r} has no out-of-reach diagnosis",
            field="session_id",
            fix="wait for one, or edit the target directly",
        )
    target, rev = stored_targets.current(store, sid)
    if int(found.get("target_revision", 0)) != rev:
        raise ConflictError(
            "the target changed after the diagnosis; it does not speak of the current target",
            field="target",
            fix="wait for a new diagnosis, or edit the target directly",
        )
    spec = store.get_session(sid)["spec"]
    normative = target_time_features(load_curve(spec.get("target_curve") or "adult_natural"))
    notes = []
    for b in found["unreachable"]:
        i = PHASES.index(b["phase"])
        if b["feature"] == "timing":
            name, base = "timing_offset_frac", float(normative.peak_time_frac[i])
            want = b["achievable"] / 100.0 - base
        else:
            name, base = "peak_offset_deg", float(normative.peak_angle_deg[i])
            want = b["achievable"] - base
        lim = CLINICAL_LIMITS[name]
        got = min(max(want, lim.low), lim.high)
        if got != want:
            notes.append(f"{b['phase']} {b['feature']} taken at the clinical limit")
        target = target.with_phase(b["phase"], **{name: got})
    why = reason.strip() + (f" ({'; '.join(notes)})" if notes else "")
    return stored_targets.set_target(store, sid, target, author, why, source="achievable")
