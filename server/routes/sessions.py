"""Tuning sessions: create, control (start, pause, resume, stop, emergency stop), manual
override, approve mode, history (updates, cycles, events, audit) and exports.

Every control call goes to app.session.manager.SessionManager with the logged-in user as the actor;
the manager records the action in the audit log and publishes it on the bus.
"""

from __future__ import annotations

import asyncio
import tempfile
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query
from fastapi.responses import Response
from starlette.requests import HTTPConnection

from app.clinic.wording import clinician_text
from app.errors import ForbiddenError
from app.session.specs import SessionSpec, SimPlantSpec
from app.storage.typed_rows import EstopReply, SessionView, UpdateRow
from plant.types import ImpedanceParams
from server.checked_rows import valid_row, valid_rows
from server.deps import Ctx, CurrentUser, FastCtx, fast_user, user_of
from server.schemas import (
    PROBLEMS,
    ApproveIn,
    ApproveModeIn,
    AuditOut,
    DeployIn,
    DeployOut,
    EventOut,
    OverrideIn,
    ReleaseIn,
    SessionDetail,
    SessionOut,
)
from server.viewer.geometry import walker_geometry

router = APIRouter(prefix="/api/sessions", tags=["sessions"], responses=PROBLEMS)


@router.get("", response_model=list[SessionOut])
def list_sessions(
    user: CurrentUser, ctx: Ctx, patient_id: str | None = Query(None, max_length=64)
) -> list[dict[str, Any]]:
    """Sessions, oldest first, optionally of one patient."""
    return valid_rows(SessionOut, ctx.manager.list(patient_id), "session")


@router.post("", status_code=201, response_model=SessionDetail)
def create_session(spec: SessionSpec, user: CurrentUser, ctx: Ctx) -> SessionView:
    """Create a session from its spec (state created; call start to walk). Initial
    parameters outside the plant's bounds (known now for a sim plant) are refused before
    anything is stored."""
    return ctx.manager.create(spec, user.username)


@router.get("/{session_id}", response_model=SessionDetail)
def get_session(session_id: str, user: CurrentUser, ctx: Ctx) -> SessionDetail:
    return valid_row(SessionDetail, ctx.manager.get(session_id), "session")


def _action(name: str) -> None:
    def handler(session_id: str, user: CurrentUser, ctx: Ctx) -> SessionView:
        getattr(ctx.manager, name)(session_id, user.username)
        return ctx.manager.get(session_id)

    handler.__name__ = f"{name}_session"
    handler.__doc__ = {
        "start": "Start walking and tuning.",
        "pause": "Pause after the current impedance update.",
        "resume": "Resume a paused or interrupted session.",
        "stop": "Stop the session for good.",
        "reject": "Discard the proposed update (approve mode); returns once it is recorded.",
    }[name]
    router.add_api_route(
        f"/{{session_id}}/{name}",
        handler,
        methods=["POST"],
        name=name,
        response_model=SessionDetail,
    )


for _name in ("start", "pause", "resume", "stop", "reject"):
    _action(_name)


STOP_HEADER = "X-Kneetune-Stop"
"""Header carrying a session's stop capability (`safety.stop_capability`)."""


async def estop_actor(session_id: str, conn: HTTPConnection, ctx: FastCtx) -> str:
    """Who sends the e-stop: the holder of the session's stop capability (header
    X-Kneetune-Stop: it works when the login expired, and for this session's e-stop only),
    else the logged-in user. A wrong capability is refused (403), never ignored."""
    cap = conn.headers.get(STOP_HEADER)
    if cap is None:
        return (await fast_user(conn, ctx)).username
    if not ctx.manager.stop_capability_valid(session_id, cap):
        raise ForbiddenError(
            f"{STOP_HEADER} is not this session's stop capability",
            fix="reload the session page (its stop capability comes with the session)",
            code="bad_stop_capability",
        )
    user = user_of(conn, ctx)
    return f"{user.username if user is not None else 'page'} (stop capability)"


@router.post("/{session_id}/estop", response_model=SessionDetail, name="estop")
async def estop_session(
    session_id: str, ctx: FastCtx, actor: str = Depends(estop_actor)
) -> EstopReply:
    """Emergency stop: the latched stop to the plant at once (it holds its safe set and stops
    walking until a clinician releases it); the session ends `estopped`. The fast lane: this
    route runs on the event loop and in its own small thread pool, never behind other
    requests or password hashing. `estop.confirmed` false means the plant could not confirm
    yet (device link down): the stop is re-sent on reconnection before anything else. With
    the header X-Kneetune-Stop set to the session's `safety.stop_capability` it needs no
    login (audited as sent by that capability)."""
    loop = asyncio.get_running_loop()
    out: EstopReply = await loop.run_in_executor(
        ctx.estop_pool, ctx.manager.estop, session_id, actor
    )
    return out


@router.post("/{session_id}/release-estop", response_model=SessionDetail)
def release_estop(session_id: str, body: ReleaseIn, user: CurrentUser, ctx: Ctx) -> SessionView:
    """Release the emergency-stop latch (audited): `params` must be the parameters the
    clinician was shown as what the knee will be set to (`safety.release_params`, the
    plant's safe set) and `latch` the latch shown (`safety.latch`). Refused (409) for an
    older latch (an e-stop came after the one shown: the knee stays latched) and while the
    plant cannot confirm the release."""
    shown = ImpedanceParams.from_mapping(body.params.model_dump())
    return ctx.manager.release_estop(session_id, shown, body.latch, user.username)


@router.get("/{session_id}/deploy", response_model=DeployOut)
def deploy_options(session_id: str, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """What the knee can keep after the end (the tuned set, the best set seen, the starting
    set) with their values, what the plant reports it holds now and the last deployment."""
    return ctx.manager.deploy_options(session_id)


@router.post("/{session_id}/deploy", response_model=SessionDetail)
def deploy_set(session_id: str, body: DeployIn, user: CurrentUser, ctx: Ctx) -> SessionView:
    """Put the chosen set on the knee (audited; event `deployed`): `params` must be the values
    the review showed for `choice`. Where the device stores an everyday set it is written
    there; otherwise it lasts until the knee is switched off. 409 unless the session ended
    succeeded or stopped, or when the knee cannot be reached."""
    shown = ImpedanceParams.from_mapping(body.params.model_dump())
    return ctx.manager.deploy(session_id, body.choice, shown, user.username)


@router.post("/{session_id}/approve", response_model=SessionDetail, name="approve")
def approve_session(
    session_id: str, user: CurrentUser, ctx: Ctx, body: ApproveIn | None = None
) -> SessionView:
    """Apply the proposed update (approve mode), or, with `params`, the clinician's edit of
    it (checked against the plant's bounds); returns once it is applied."""
    params = None
    if body is not None and body.params is not None:
        params = ImpedanceParams.from_mapping(body.params.model_dump())
    ctx.manager.approve(session_id, user.username, params)
    return ctx.manager.get(session_id)


@router.put("/{session_id}/override", response_model=SessionDetail)
def override(session_id: str, body: OverrideIn, user: CurrentUser, ctx: Ctx) -> SessionView:
    """Apply the clinician's 12 parameters (checked against the plant's bounds first)."""
    params = ImpedanceParams.from_mapping(body.params.model_dump())
    ctx.manager.override(session_id, params, user.username)
    return ctx.manager.get(session_id)


@router.put("/{session_id}/approve-mode", response_model=SessionDetail)
def approve_mode(session_id: str, body: ApproveModeIn, user: CurrentUser, ctx: Ctx) -> SessionView:
    """In approve mode each proposed update waits for approve or reject. Turning it off while
    a proposal waits needs `pending`: "approve" applies it, "reject" discards it."""
    ctx.manager.set_approve_mode(session_id, body.on, user.username, body.pending)
    return ctx.manager.get(session_id)


@router.get("/{session_id}/updates", response_model=list[dict[str, Any]])
def updates(session_id: str, user: CurrentUser, ctx: Ctx) -> list[UpdateRow]:
    """Every impedance update (features, costs, parameters per phase)."""
    return ctx.store.list_updates(session_id)


@router.get("/{session_id}/events", response_model=list[EventOut])
def events(session_id: str, user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """The session's events, oldest first; `text` is the clinician's wording
    (app.clinic.wording)."""
    rows = valid_rows(EventOut, ctx.store.list_events(session_id), "event")
    for e in rows:
        e["text"] = clinician_text(e["kind"], e["phase"], e["message"], e["actor"])
    return rows


@router.get("/{session_id}/audit", response_model=list[AuditOut])
def audit(session_id: str, user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """Who did what to this session, and when (Unix s)."""
    if not ctx.store.exists("sessions", "id", session_id):
        ctx.store.get_session(session_id)  # the 404 problem
    return valid_rows(AuditOut, ctx.store.list_audit(session_id), "audit entry")


def _download(data: bytes, media: str, name: str) -> Response:
    return Response(
        data, media_type=media, headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get("/{session_id}/export.json", response_class=Response)
def export_json(session_id: str, user: CurrentUser, ctx: Ctx) -> Response:
    """The whole session as JSON (metadata, parameters, samples, cycles, policies, events,
    audit)."""
    from app.storage.export import export_json as to_json

    data = to_json(ctx.store, session_id)
    ctx.store.audit(user.username, "session.export", session_id, {"format": "json"})
    return _download(data, "application/json", f"kneetune-{session_id}.json")


@router.get("/{session_id}/export.zip", response_class=Response)
def export_zip(session_id: str, user: CurrentUser, ctx: Ctx) -> Response:
    """The whole session as CSV files in a zip."""
    from app.storage.export import export_zip as to_zip

    data = to_zip(ctx.store, session_id)
    ctx.store.audit(user.username, "session.export", session_id, {"format": "zip"})
    return _download(data, "application/zip", f"kneetune-{session_id}.zip")


@router.get("/{session_id}/export.rrd", response_class=Response)
def export_rrd(session_id: str, user: CurrentUser, ctx: Ctx) -> Response:
    """A rerun recording of the session (opens in the Rerun viewer)."""
    from app.storage.recording import write_rrd

    ctx.store.get_session(session_id)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{session_id}.rrd"
        write_rrd(ctx.store, session_id, path)
        data = path.read_bytes()
    ctx.store.audit(user.username, "session.export", session_id, {"format": "rrd"})
    return _download(data, "application/octet-stream", f"kneetune-{session_id}.rrd")


@router.get("/{session_id}/export.c3d", response_class=Response)
def export_c3d(
    session_id: str,
    user: CurrentUser,
    ctx: Ctx,
    update: Annotated[
        int | None,
        Query(ge=0, le=2**31 - 1, description="one impedance update's cycles only (a trial)"),
    ] = None,
) -> Response:
    """The session's gait cycles (or one update's) as one C3D file for gait-lab software:
    knee angle, velocity, load and phase, with Foot Strike / Foot Off events
    (app.storage.c3d). 409 when there is no cycle, or more than one file holds."""
    from app.storage.c3d import export_c3d as to_c3d

    data = to_c3d(ctx.store, session_id, update)
    ctx.store.audit(
        user.username, "session.export", session_id, {"format": "c3d", "update": update}
    )
    tail = "" if update is None else f"-update-{update:04d}"
    return _download(data, "application/octet-stream", f"kneetune-{session_id}{tail}.c3d")


@router.get("/{session_id}/export.c3d.zip", response_class=Response)
def export_c3d_zip(session_id: str, user: CurrentUser, ctx: Ctx) -> Response:
    """Every impedance update's cycles as one C3D file each (update-NNNN.c3d) in a zip."""
    from app.storage.c3d import export_c3d_zip as to_zip

    data = to_zip(ctx.store, session_id)
    ctx.store.audit(user.username, "session.export", session_id, {"format": "c3d.zip"})
    return _download(data, "application/zip", f"kneetune-{session_id}-c3d.zip")


@router.get("/{session_id}/viewer")
def viewer(session_id: str, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """URL of the 3D walker view (viser, 127.0.0.1) now following this session, carrying a
    fresh access token for the iframe (the view refuses requests without one), or null when
    the view is turned off (KNEETUNE_VIEWER_ENABLED=false) or the plant is not simulated."""
    s = ctx.store.get_session(session_id)
    plant = (s.get("spec") or {}).get("plant") or {}
    if ctx.viewer is None or plant.get("kind") != "sim":
        return {"url": None}
    ctx.viewer.watch(session_id, walker_geometry(SimPlantSpec.model_validate(plant)))
    return {"url": ctx.viewer.url_for(session_id)}
