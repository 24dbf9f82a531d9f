"""Typed request and response bodies of the REST API (shown in the OpenAPI docs at /docs)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim.patients import PRESETS


class Strict(BaseModel):
    """Request bodies refuse unknown fields, so a typo is an error and not silently dropped."""

    model_config = ConfigDict(extra="forbid")


class Credentials(Strict):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=256)


class UserOut(BaseModel):
    id: int
    username: str
    role: Literal["clinician", "admin"]
    display_name: str
    active: bool
    created_at: float = Field(description="Unix s")


class LoginOut(BaseModel):
    user: UserOut
    expires_at_s: float = Field(description="expiry of the session cookie, Unix s")


class TokenOut(BaseModel):
    token: str = Field(description="send as `Authorization: Bearer <token>`")
    token_type: Literal["bearer"] = "bearer"
    expires_at_s: float = Field(description="expiry of the token, Unix s")
    user: UserOut


class UserIn(Strict):
    username: str = Field(min_length=2, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    password: str = Field(min_length=10, max_length=256)
    role: Literal["clinician", "admin"] = "clinician"
    display_name: str = Field("", max_length=200)


class UserPatch(Strict):
    password: str | None = Field(None, min_length=10, max_length=256)
    role: Literal["clinician", "admin"] | None = None
    display_name: str | None = Field(None, max_length=200)
    active: bool | None = None


def _check_preset(v: str | None) -> str | None:
    if v is not None and v not in PRESETS:
        raise ValueError(f"unknown sim preset {v!r}: use one of {', '.join(sorted(PRESETS))}")
    return v


class PatientIn(Strict):
    """A patient record (fields of app.storage.store.PATIENT_FIELDS); units in the names."""

    name: str = Field(min_length=1, max_length=120, description="display name or pseudonym")
    preset: str | None = Field(
        None, max_length=64, description="sim walker preset for simulated sessions"
    )
    side: Literal["left", "right"] | None = Field(None, description="prosthetic side")
    body_mass_kg: float | None = Field(None, ge=20.0, le=250.0, allow_inf_nan=False)
    height_m: float | None = Field(None, ge=1.0, le=2.3, allow_inf_nan=False)
    cadence_steps_per_min: float | None = Field(
        None, ge=40.0, le=160.0, allow_inf_nan=False, description="walking cadence, steps/min"
    )
    notes: str = Field("", max_length=4000)
    data: dict[str, Any] | None = Field(None, description="free-form extra fields (JSON)")

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str | None) -> str | None:
        return _check_preset(v)


class PatientPatch(Strict):
    name: str | None = Field(None, min_length=1, max_length=120)
    preset: str | None = Field(None, max_length=64)
    side: Literal["left", "right"] | None = None
    body_mass_kg: float | None = Field(None, ge=20.0, le=250.0, allow_inf_nan=False)
    height_m: float | None = Field(None, ge=1.0, le=2.3, allow_inf_nan=False)
    cadence_steps_per_min: float | None = Field(None, ge=40.0, le=160.0, allow_inf_nan=False)
    notes: str | None = Field(None, max_length=4000)
    data: dict[str, Any] | None = None

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str | None) -> str | None:
        return _check_preset(v)


class PhaseValues(Strict):
    k_nm_per_deg: float = Field(allow_inf_nan=False)
    theta_e_deg: float = Field(allow_inf_nan=False)
    c_nms_per_deg: float = Field(allow_inf_nan=False)


class ParamsIn(Strict):
    """All 12 impedance parameters (K Nm/deg, theta_e deg, C Nm s/deg per phase)."""

    STF: PhaseValues
    STE: PhaseValues
    SWF: PhaseValues
    SWE: PhaseValues


class OverrideIn(Strict):
    params: ParamsIn


class ApproveModeIn(Strict):
    on: bool
    pending: Literal["approve", "reject"] | None = Field(
        None, description="turning approve mode off: apply or discard the waiting proposal"
    )


class ApproveIn(Strict):
    params: ParamsIn | None = Field(
        None, description="the clinician's edit of the proposal (all 12 values); null: as is"
    )


class Open(BaseModel):
    """Response models list the documented fields; further stored fields pass through."""

    model_config = ConfigDict(extra="allow")


class PatientOut(Open):
    id: str
    name: str
    preset: str | None
    side: str | None
    body_mass_kg: float | None
    height_m: float | None
    cadence_steps_per_min: float | None = None
    notes: str
    data: dict[str, Any]
    created_at: float = Field(description="Unix s")
    updated_at: float = Field(description="Unix s")


class SessionOut(Open):
    id: str
    patient_id: str
    mode: str
    state: Literal[
        "created", "running", "paused", "succeeded", "stopped", "failed", "interrupted",
        "estopped",
    ]  # fmt: skip
    reason: str | None
    update_index: int = Field(description="impedance updates completed")
    created_by: str
    created_at: float = Field(description="Unix s")
    updated_at: float = Field(description="Unix s")
    started_at: float | None = None
    ended_at: float | None = None


class SessionDetail(SessionOut):
    spec: dict[str, Any] = Field(description="the app.session.specs.SessionSpec it runs")
    live: bool = Field(description="a worker thread is running it in this process")
    proposed: dict[str, dict[str, float]] | None = Field(
        description="parameters waiting for approve or reject (approve mode)"
    )
    proposal: dict[str, Any] | None = Field(
        None,
        description="the waiting proposal with its explanation per phase "
        "(app.session.explain), or null",
    )
    approve_mode: bool | None = Field(None, description="approve mode in force (or asked for)")
    params: dict[str, dict[str, float]] | None = Field(
        None, description="parameters applied now (live sessions only)"
    )
    knee_params: dict[str, dict[str, float]] | None = Field(
        default=None,
        description="the parameters in force at the knee: the engine's while it runs, the "
        "plant's safe set after any stop",
    )
    safety: dict[str, Any] | None = Field(
        default=None,
        description="link: linked | lost | null (no plant here); latched (emergency-stop "
        "latch not yet released); confirmed (the plant confirmed the latch); release_params "
        "(what a release sets the knee to)",
    )
    estop: dict[str, Any] | None = Field(
        default=None,
        description="only in the reply of estop: confirmed, acked_at_wall_s (Unix s of the "
        "plant's acknowledgment), plant_ack_ms",
    )


class ReleaseIn(Strict):
    """The release of an emergency-stop latch: the parameters the clinician was shown as what
    the knee will be set to (they must equal the plant's safe set)."""

    params: ParamsIn


class AuditOut(Open):
    id: int
    ts: float = Field(description="Unix s")
    actor: str
    action: str
    target: str
    session_id: str | None
    details: dict[str, Any]


class EventOut(Open):
    id: int
    session_id: str
    update_index: int
    kind: str
    phase: str | None
    actor: str
    message: str
    details: dict[str, Any]
    created_at: float = Field(description="Unix s")


class JobOut(Open):
    id: str
    kind: str
    state: Literal["queued", "running", "done", "failed"]
    params: dict[str, Any]
    result: dict[str, Any] | None = None
    error: str | None = None
    created_at: float
    updated_at: float


class Problem(BaseModel):
    """The one error shape of the API (media type application/problem+json)."""

    type: str
    title: str
    status: int
    detail: str
    code: str
    field: str | None
    fix: str
    errors: list[dict[str, Any]]


PROBLEMS: dict[int | str, dict[str, Any]] = {
    s: {"model": Problem, "description": d}
    for s, d in (
        (401, "not logged in"),
        (403, "role not allowed"),
        (404, "no such resource"),
        (409, "wrong state"),
        (413, "body too large"),
        (422, "invalid input"),
    )
}
