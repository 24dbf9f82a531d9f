"""Patients: create, read, update, delete (through app.storage.store.Store), and their sessions."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response

from server.checked_rows import valid_row, valid_rows
from server.deps import AdminUser, Ctx, CurrentUser
from server.schemas import PROBLEMS, PatientIn, PatientOut, PatientPatch, SessionOut

router = APIRouter(prefix="/api/patients", tags=["patients"], responses=PROBLEMS)


@router.get("", response_model=list[PatientOut])
def list_patients(user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """Every patient, oldest first."""
    return valid_rows(PatientOut, ctx.store.list_patients(), "patient")


@router.post("", status_code=201, response_model=PatientOut)
def create_patient(body: PatientIn, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Create a patient; `preset` names the sim walker used for simulated sessions."""
    p = ctx.store.create_patient(body.model_dump(exclude_none=True))
    ctx.store.audit(user.username, "patient.create", f"patient:{p['id']}", {"name": p["name"]})
    return p


@router.get("/{patient_id}", response_model=PatientOut)
def get_patient(patient_id: str, user: CurrentUser, ctx: Ctx) -> PatientOut:
    return valid_row(PatientOut, ctx.store.get_patient(patient_id), "patient")


@router.patch("/{patient_id}", response_model=PatientOut)
def update_patient(patient_id: str, body: PatientPatch, user: CurrentUser, ctx: Ctx) -> PatientOut:
    """Change the given fields only."""
    data = body.model_dump(exclude_unset=True)
    # not nullable: an explicit null means no change ({} clears data or the clinical record)
    for required in ("name", "notes", "data", "clinical"):
        if data.get(required, "") is None:
            del data[required]
    before = ctx.store.get_patient(patient_id).get("clinical") if "clinical" in data else None
    p = ctx.store.update_patient(patient_id, data)
    details: dict[str, Any] = {"changed": sorted(data)}
    if "clinical" in data:  # the chart keeps what the record said before and after
        details["clinical"] = {"old": before, "new": p.get("clinical")}
    ctx.store.audit(user.username, "patient.update", f"patient:{patient_id}", details)
    return valid_row(PatientOut, p, "patient")


@router.delete("/{patient_id}", status_code=204)
def delete_patient(patient_id: str, admin: AdminUser, ctx: Ctx) -> Response:
    """Delete a patient without sessions (admin only; sessions are never deleted here)."""
    ctx.store.delete_patient(patient_id)
    ctx.store.audit(admin.username, "patient.delete", f"patient:{patient_id}", {})
    return Response(status_code=204)


@router.get("/{patient_id}/sessions", response_model=list[SessionOut])
def patient_sessions(patient_id: str, user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """The patient's session history, oldest first."""
    if not ctx.store.exists("patients", "id", patient_id):
        ctx.store.get_patient(patient_id)  # the 404 problem
    return valid_rows(SessionOut, ctx.store.list_sessions(patient_id), "session")
