"""The clinic visit: session notes, the session report (PDF and HTML), starting a new
session from an earlier one, adjustments in clinical terms, visits (appointments that group
sessions) and their comparison over time."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path
from fastapi.responses import HTMLResponse, Response
from pydantic import Field

from app.clinic import adjust, notes, visits
from app.integers import Integer
from app.storage import visitstore
from server.deps import Ctx, CurrentUser
from server.schemas import NAME_PATTERN, PROBLEMS, SessionVisitIn, Strict, VisitIn, VisitPatch

router = APIRouter(prefix="/api", tags=["clinic"], responses=PROBLEMS)


class NoteIn(Strict):
    text: str = Field(
        min_length=1,
        max_length=notes.MAX_NOTE_CHARS,
        pattern=NAME_PATTERN,
        description="the note; at least one character that is not white space",
    )


class AdjustIn(Strict):
    name: str = Field(
        description="an adjustment of GET /api/adjustments",
        json_schema_extra={"enum": list(sorted(adjust.ADJUSTMENTS))},
    )
    steps: Integer = Field(1, ge=1, le=adjust.MAX_STEPS, description="how many steps of it")


NoteId = Annotated[int, Path(ge=1, le=2**53 - 1, description="the note's id")]


@router.get("/sessions/{session_id}/notes")
def list_notes(session_id: str, user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """The clinician's notes of a session, oldest first."""
    return notes.list_notes(ctx.store, session_id)


@router.post("/sessions/{session_id}/notes", status_code=201)
def add_note(session_id: str, body: NoteIn, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Add a note (audited)."""
    note = notes.add_note(ctx.store, session_id, body.text, user.username)
    ctx.bus.publish(session_id, {"type": "note", "note": note})
    return note


@router.patch("/sessions/{session_id}/notes/{note_id}")
def edit_note(
    session_id: str, note_id: NoteId, body: NoteIn, user: CurrentUser, ctx: Ctx
) -> dict[str, Any]:
    """Change a note's text (audited with the old and the new text)."""
    note = notes.edit_note(ctx.store, session_id, note_id, body.text, user.username)
    ctx.bus.publish(session_id, {"type": "note", "note": note})
    return note


def _report(ctx: Any, session_id: str, user: Any, fmt: str) -> dict[str, Any]:
    from app.report.data import gather

    data = gather(ctx.store, session_id)
    ctx.store.audit(user.username, "session.report", session_id, {"format": fmt})
    return data


@router.get("/sessions/{session_id}/report.pdf", response_class=Response)
def report_pdf(session_id: str, user: CurrentUser, ctx: Ctx) -> Response:
    """The session report as a PDF (generated here with fpdf2)."""
    from app.report.pdf import render_pdf

    data = render_pdf(_report(ctx, session_id, user, "pdf"))
    name = f"kneetune-report-{session_id[:8]}.pdf"
    return Response(
        data,
        media_type="application/pdf",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get("/sessions/{session_id}/report.html", response_class=HTMLResponse)
def report_html(session_id: str, user: CurrentUser, ctx: Ctx) -> HTMLResponse:
    """The session report as a print-friendly HTML page."""
    from app.report.html import REPORT_CSP, render_html

    page = render_html(_report(ctx, session_id, user, "html"), pdf_href="report.pdf")
    return HTMLResponse(
        page, headers={"Cache-Control": "no-store", "Content-Security-Policy": REPORT_CSP}
    )


@router.get("/sessions/{session_id}/start-from")
def start_from(session_id: str, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """What a new session needs to continue from this one: its final parameters, plant,
    mode and phase options, and the phases with a learned policy to carry over."""
    return visits.start_from(ctx.store, session_id)


@router.post("/sessions/{session_id}/carry-policy", status_code=201)
def carry_policy(session_id: str, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Store this session's final learned policy (per phase) for a new session to start
    from (initial_policy "pretrained" with the returned policy_id)."""
    return {"policy_id": visits.carry_policy(ctx.store, session_id, user.username)}


@router.get("/adjustments")
def adjustments(user: CurrentUser) -> list[dict[str, Any]]:
    """Adjustments in clinical terms, each with its documented parameter changes."""
    return [a.to_dict() for a in adjust.ADJUSTMENTS.values()]


@router.post("/sessions/{session_id}/adjustments/preview")
def preview_adjustment(
    session_id: str, body: AdjustIn, user: CurrentUser, ctx: Ctx
) -> dict[str, Any]:
    """The 12 parameters an adjustment would give from the ones applied now, inside the
    plant's bounds. Nothing is applied: send `params` to PUT /api/sessions/{id}/override."""
    current, bounds = ctx.manager.live_params(session_id)
    return adjust.preview(body.name, current, bounds, body.steps)


@router.get("/patients/{patient_id}/visits")
def patient_visits(patient_id: str, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """The patient's visits compared over time: per visit its date, clinician, reason and
    sessions, the target and knee set it carries forward, the final knee profile (101
    points) and the knee Gait Variable Score against the normative band."""
    return visits.compare_visits(ctx.store, patient_id)


@router.get("/patients/{patient_id}/visit-list")
def list_patient_visits(patient_id: str, user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """The patient's visits (appointments: date, clinician, reason), oldest first."""
    return visitstore.list_visits(ctx.store, patient_id)


@router.post("/patients/{patient_id}/visits", status_code=201)
def create_visit(patient_id: str, body: VisitIn, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Open a visit (an appointment); the patient's later sessions of that day join it."""
    fields = body.model_dump(exclude_none=True)
    return visitstore.create_visit(ctx.store, patient_id, fields, user.username)


@router.patch("/visits/{visit_id}")
def update_visit(visit_id: str, body: VisitPatch, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Change a visit's date, clinician or reason (audited with the old and new values)."""
    fields = body.model_dump(exclude_none=True)
    return visitstore.update_visit(ctx.store, visit_id, fields, user.username)


@router.put("/sessions/{session_id}/visit")
def move_session(
    session_id: str, body: SessionVisitIn, user: CurrentUser, ctx: Ctx
) -> dict[str, Any]:
    """Put the session into another visit of its patient (audited)."""
    return visitstore.move_session(ctx.store, session_id, body.visit_id, user.username)
