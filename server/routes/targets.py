"""The clinician's target of a session (docs/dev/app.md "The clinician's target"): read it with
its revisions and the clinical limits, change it (audited: who, when, why, the patient's own
words), and accept the achievable values of an out-of-reach diagnosis
(docs/research/tuning.md "Out of reach"). A change takes effect at the session's next update."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import Field

from app.session import reach, symmetry
from app.storage import targets
from server.deps import Ctx, CurrentUser
from server.schemas import NAME_PATTERN, PROBLEMS, Strict
from tuner.normative import load_curve, target_time_features
from tuner.target import CLINICAL_LIMITS, FIELDS

router = APIRouter(prefix="/api/sessions", tags=["targets"], responses=PROBLEMS)


def _limited(default: float, name: str, description: str) -> Any:
    """A target field whose schema carries its clinical limits (tuner.target), so a value
    the schema allows is one the route accepts."""
    lim = CLINICAL_LIMITS[name]
    return Field(default, ge=lim.low, le=lim.high, description=description)


class PhaseTargetIn(Strict):
    peak_offset_deg: float = _limited(0.0, "peak_offset_deg", "target peak - normative peak, deg")
    timing_offset_frac: float = _limited(
        0.0, "timing_offset_frac", "target time - normative time, fraction of the cycle"
    )
    peak_tol_deg: float = _limited(1.5, "peak_tol_deg", "tolerated |peak error|, deg")
    timing_tol_frac: float = _limited(
        0.03, "timing_tol_frac", "tolerated |timing error|, cycle fraction"
    )


class PhasesTargetIn(Strict):
    """Per phase its target; a phase left out keeps the normative default."""

    STF: PhaseTargetIn | None = None
    STE: PhaseTargetIn | None = None
    SWF: PhaseTargetIn | None = None
    SWE: PhaseTargetIn | None = None


class TargetIn(Strict):
    target: PhasesTargetIn = Field(
        description="per phase (STF, STE, SWF, SWE) its target; a phase left out keeps the "
        "normative default"
    )
    reason: str = Field(
        min_length=1,
        max_length=targets.MAX_REASON_CHARS,
        pattern=NAME_PATTERN,
        description="why the target changes",
    )
    preference: str | None = Field(
        None,
        max_length=targets.MAX_REASON_CHARS,
        description="the patient's own words, when the change follows them",
    )


class ReasonIn(Strict):
    reason: str = Field(
        min_length=1,
        max_length=targets.MAX_REASON_CHARS,
        pattern=NAME_PATTERN,
        description="why the achievable values become the target",
    )


def _view(ctx: Any, session_id: str) -> dict[str, Any]:
    target, rev = targets.current(ctx.store, session_id)
    spec = ctx.store.get_session(session_id)["spec"]
    normative = target_time_features(load_curve(spec.get("target_curve") or "adult_natural"))
    return {
        "session_id": session_id,
        "revision": rev,
        "is_default": target.is_default,
        "target": target.to_mapping(),
        "phases": targets.describe(target, normative),
        "limits": {
            f: {
                "low": CLINICAL_LIMITS[f].low,
                "high": CLINICAL_LIMITS[f].high,
                "unit": CLINICAL_LIMITS[f].unit,
            }
            for f in FIELDS
        },
        "history": targets.history(ctx.store, session_id),
        "out_of_reach": reach.latest(ctx.store, session_id),
    }


def _publish(ctx: Any, session_id: str, row: dict[str, Any]) -> None:
    ctx.bus.publish(
        session_id,
        {"type": "target", "revision": row["revision"], "source": row["source"]},
    )


@router.get("/{session_id}/target")
def get_target(session_id: str, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """The session's target (revision 0: the normative default), per phase as drawn on the
    live plot, the clinical limits, every revision (who, when, why) and the latest
    out-of-reach diagnosis (null when none)."""
    return _view(ctx, session_id)


@router.put("/{session_id}/target")
def put_target(session_id: str, body: TargetIn, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Set the session's target (a new revision, audited; in force from the next update).
    Values outside the clinical limits are refused with the field and the allowed range."""
    mapping = {p: v.model_dump() for p, v in body.target if v is not None}
    target = targets.parse_target(mapping)
    row = targets.set_target(
        ctx.store, session_id, target, user.username, body.reason, body.preference
    )
    _publish(ctx, session_id, row)
    return _view(ctx, session_id)


@router.post("/{session_id}/target/accept-achievable")
def accept_achievable(
    session_id: str, body: ReasonIn, user: CurrentUser, ctx: Ctx
) -> dict[str, Any]:
    """Make the nearest achievable values of the latest out-of-reach diagnosis the target
    (a new revision, source "achievable"; the other choice is to stop the session)."""
    row = reach.accept_achievable(ctx.store, session_id, user.username, body.reason)
    _publish(ctx, session_id, row)
    return _view(ctx, session_id)


class SymmetryIn(Strict):
    note: str = Field(
        "",
        max_length=200,
        description="the clinician's note, appended to the audited reason (optional)",
    )


@router.post("/{session_id}/target/symmetry")
def match_sound_side(
    session_id: str, body: SymmetryIn, user: CurrentUser, ctx: Ctx
) -> dict[str, Any]:
    """Make the sound knee's measured per-phase extrema the target (a new revision, source
    "symmetry", audited; offsets clipped to the clinical limits, each clipped field named in
    the reason and in `symmetry.clipped`). Measured on the session's recent cycles while it
    walks; 409 when its plant reports no sound side (a device, the reference walker)."""
    ctx.store.get_session(session_id)
    cycles = ctx.manager.sound_cycles(session_id)
    row, result = symmetry.apply(ctx.store, session_id, cycles, user.username, body.note)
    _publish(ctx, session_id, row)
    return {**_view(ctx, session_id), "symmetry": symmetry.to_mapping(result)}
