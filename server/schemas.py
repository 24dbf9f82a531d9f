"""Typed request and response bodies of the REST API (shown in the OpenAPI docs at /docs)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pydantic.json_schema import JsonDict, JsonValue

from app.accounts import common_passwords, validate_password
from app.clinic.record import DATA_ALIASES, ClinicalRecord, check_data_keys
from app.errors import InvalidInputError
from app.storage.jsoncol import FREE_JSON_MAX_BYTES, FREE_JSON_MAX_DEPTH, check_free_json
from app.storage.visitstore import MAX_CLINICIAN_CHARS, MAX_REASON_CHARS
from plant.types import PARAM_LIMITS, PARAM_NAMES
from sim.patients import OFFERED

NAME_PATTERN = r"\S"
"""A name must hold at least one character that is not white space."""
CLINICAL_DESCRIPTION = (
    "the clinical record: age, sex, amputation level, etiology, K-level (MFCL), time since "
    "amputation, residual-limb length, socket, suspension, knee and foot components, notes"
)
_REFUSED: list[JsonValue] = list(sorted(DATA_ALIASES))
DATA_KEYS: JsonDict = {"propertyNames": {"not": {"enum": _REFUSED}}}
"""The data object refuses the names of checked fields (app.clinic.record.DATA_ALIASES)."""
DATA_DESCRIPTION = (
    f"free-form extra fields (a JSON object, at most {FREE_JSON_MAX_DEPTH} levels deep and "
    f"{FREE_JSON_MAX_BYTES} bytes; finite numbers and valid Unicode only; no key that names "
    "a checked field such as mass_kg, height_m, cadence or age: send those as their fields)"
)


def _check_data(v: dict[str, Any] | None) -> dict[str, Any] | None:
    if v is not None:
        try:
            check_free_json(v, field="data")
            check_data_keys(v)
        except InvalidInputError as e:
            raise ValueError(e.message) from None
    return v


def _check_name(v: str | None) -> str | None:
    if v is not None and not v.strip():
        raise ValueError("the name is blank: give at least one visible character")
    return v.strip() if v is not None else None


class Strict(BaseModel):
    """Request bodies refuse unknown fields, so a typo is an error and not silently dropped."""

    model_config = ConfigDict(extra="forbid", strict=True)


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


def _password_schema(schema: JsonDict) -> None:
    """The schema says what validate_password enforces: not one of the common passwords."""
    schema["not"] = {"enum": [*sorted(common_passwords())]}
    schema["description"] = (
        "10 to 256 characters, not one of the common passwords shipped in "
        "app/common_passwords.txt (compared case-insensitively)"
    )


def _check_password(v: str | None) -> str | None:
    if v is not None:
        try:
            validate_password(v)
        except InvalidInputError as e:
            raise ValueError(e.message) from None
    return v


class UserIn(Strict):
    username: str = Field(min_length=2, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    password: str = Field(min_length=10, max_length=256, json_schema_extra=_password_schema)
    role: Literal["clinician", "admin"] = "clinician"
    display_name: str = Field("", max_length=200)

    @field_validator("password")
    @classmethod
    def _not_common(cls, v: str) -> str | None:
        return _check_password(v)


class UserPatch(Strict):
    password: str | None = Field(
        None, min_length=10, max_length=256, json_schema_extra=_password_schema
    )

    role: Literal["clinician", "admin"] | None = None
    display_name: str | None = Field(None, max_length=200)
    active: bool | None = None

    @field_validator("password")
    @classmethod
    def _not_common(cls, v: str | None) -> str | None:
        return _check_password(v)


PRESET_FIELD: JsonDict = {"enum": [*sorted(OFFERED)]}


def _check_preset(v: str | None) -> str | None:
    if v is not None and v not in OFFERED:
        raise ValueError(f"unknown sim preset {v!r}: use one of {', '.join(sorted(OFFERED))}")
    return v


class PatientIn(Strict):
    """A patient record (fields of app.storage.store.PATIENT_FIELDS); units in the names."""

    name: str = Field(
        min_length=1, max_length=120, pattern=NAME_PATTERN, description="display name or pseudonym"
    )
    preset: str | None = Field(
        None,
        max_length=64,
        description="sim walker preset for simulated sessions",
        json_schema_extra=PRESET_FIELD,
    )
    side: Literal["left", "right"] | None = Field(None, description="prosthetic side")
    body_mass_kg: float | None = Field(None, ge=20.0, le=250.0, allow_inf_nan=False)
    height_m: float | None = Field(None, ge=1.0, le=2.3, allow_inf_nan=False)
    cadence_steps_per_min: float | None = Field(
        None, ge=40.0, le=160.0, allow_inf_nan=False, description="walking cadence, steps/min"
    )
    notes: str = Field("", max_length=4000)
    data: dict[str, Any] | None = Field(
        None, description=DATA_DESCRIPTION, json_schema_extra=DATA_KEYS
    )
    clinical: ClinicalRecord | None = Field(None, description=CLINICAL_DESCRIPTION)

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str | None) -> str | None:
        return _check_preset(v)

    @field_validator("name")
    @classmethod
    def _visible_name(cls, v: str) -> str | None:
        return _check_name(v)

    @field_validator("data")
    @classmethod
    def _plain_data(cls, v: dict[str, Any] | None) -> dict[str, Any] | None:
        return _check_data(v)


DATE_FIELD: JsonDict = {"format": "date"}


class VisitIn(Strict):
    visit_date: str | None = Field(
        None,
        min_length=10,
        max_length=10,
        description="YYYY-MM-DD (a calendar date); default today",
        json_schema_extra=DATE_FIELD,
    )
    clinician: str | None = Field(
        None,
        min_length=1,
        max_length=MAX_CLINICIAN_CHARS,
        pattern=NAME_PATTERN,
        description="who sees the patient; default the signed-in user",
    )
    reason: str = Field("", max_length=MAX_REASON_CHARS, description="why they came")


class VisitPatch(Strict):
    visit_date: str | None = Field(None, min_length=10, max_length=10, json_schema_extra=DATE_FIELD)
    clinician: str | None = Field(
        None, min_length=1, max_length=MAX_CLINICIAN_CHARS, pattern=NAME_PATTERN
    )
    reason: str | None = Field(None, max_length=MAX_REASON_CHARS)


class SessionVisitIn(Strict):
    visit_id: str = Field(min_length=1, max_length=64, description="a visit of the same patient")


class PatientPatch(Strict):
    name: str | None = Field(None, min_length=1, max_length=120, pattern=NAME_PATTERN)
    preset: str | None = Field(None, max_length=64, json_schema_extra=PRESET_FIELD)
    side: Literal["left", "right"] | None = None
    body_mass_kg: float | None = Field(None, ge=20.0, le=250.0, allow_inf_nan=False)
    height_m: float | None = Field(None, ge=1.0, le=2.3, allow_inf_nan=False)
    cadence_steps_per_min: float | None = Field(None, ge=40.0, le=160.0, allow_inf_nan=False)
    notes: str | None = Field(None, max_length=4000)
    data: dict[str, Any] | None = Field(
        None, description=DATA_DESCRIPTION, json_schema_extra=DATA_KEYS
    )
    clinical: ClinicalRecord | None = Field(
        None, description=CLINICAL_DESCRIPTION + "; replaces the whole record"
    )

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str | None) -> str | None:
        return _check_preset(v)

    @field_validator("name")
    @classmethod
    def _visible_name(cls, v: str | None) -> str | None:
        return _check_name(v)

    @field_validator("data")
    @classmethod
    def _plain_data(cls, v: dict[str, Any] | None) -> dict[str, Any] | None:
        return _check_data(v)


def _bounded(phase: str) -> type[BaseModel]:
    """The three values of one phase, inside the envelope of every knee plant
    (plant.types.PARAM_LIMITS); the session's plant checks its own, narrower bounds next and
    answers 409 naming the field (the sim's are in GET /api/catalog)."""
    from pydantic import create_model

    fields: dict[str, Any] = {
        name: (float, Field(ge=lo, le=hi, allow_inf_nan=False))
        for name, (lo, hi) in zip(PARAM_NAMES, PARAM_LIMITS, strict=True)
    }
    return create_model(f"{phase}Values", __base__=Strict, **fields)


STFValues, STEValues, SWFValues, SWEValues = (_bounded(p) for p in ("STF", "STE", "SWF", "SWE"))


class ParamsIn(Strict):
    """All 12 impedance parameters (K Nm/deg, theta_e deg, C Nm s/deg per phase), inside the
    envelope plant.types.PARAM_LIMITS; outside the session plant's own bounds: 409."""

    STF: STFValues  # type: ignore[valid-type]
    STE: STEValues  # type: ignore[valid-type]
    SWF: SWFValues  # type: ignore[valid-type]
    SWE: SWEValues  # type: ignore[valid-type]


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
    clinical: dict[str, Any] = Field(
        default_factory=dict, description="the clinical record (app.clinic.record)"
    )
    created_at: float = Field(description="Unix s")
    updated_at: float = Field(description="Unix s")


class SessionOut(Open):
    id: str
    patient_id: str
    visit_id: str | None = Field(None, description="the visit (appointment) it belongs to")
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
        "(app.clinic.explain), or null",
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
        "(what a release sets the knee to); latch (opaque id of the latch in force, which a "
        "release must name; null when none is)",
    )
    state_kinds: dict[str, dict[str, Any]] | None = Field(
        default=None,
        description="per phase, its state kind (tuner.statekind.StateKind.describe): name, "
        "draws (what the knee plot draws for the phase: peak_box, band) and the in-target "
        "counter's label and title",
    )
    estop: dict[str, Any] | None = Field(
        default=None,
        description="only in the reply of estop: confirmed, acked_at_wall_s (Unix s of the "
        "plant's acknowledgment), plant_ack_ms",
    )


class ReleaseIn(Strict):
    """The release of an emergency-stop latch: the parameters the clinician was shown as what
    the knee will be set to (they must equal the plant's safe set) and the latch shown
    (`safety.latch`; an older one, because an e-stop came since, is refused with 409)."""

    params: ParamsIn
    latch: str = Field(
        min_length=1,
        max_length=64,
        description="safety.latch of the session as shown with release_params",
    )


class DeployIn(Strict):
    """What the knee keeps after a succeeded or stopped session: the choice and its values as
    the review showed them (they must equal the choice's, else nothing is deployed)."""

    choice: Literal["tuned", "best", "start"] = Field(
        description="tuned: the set in force at the end; best: the set of the best update "
        "seen; start: the set the session started on"
    )
    params: ParamsIn


class DeployOut(Open):
    session_id: str
    state: str
    deployable: bool = Field(description="the session ended succeeded or stopped")
    choices: dict[str, Any] = Field(
        description="tuned | best | start -> {label, params, update_index, text}"
    )
    knee_params: dict[str, dict[str, float]] | None = Field(
        description="what the plant reports it holds now"
    )
    lasts: Literal["everyday", "until_power_off", "simulation"] | None = Field(
        None,
        description="how long a deployed set will last on this knee (from what the plant "
        "declared at the start): stored as its everyday set, until power-off, or a simulation",
    )
    lasts_text: str | None = Field(None, description="the same in words, for the clinician")
    deployed: dict[str, Any] | None = Field(
        description="the last deployment: choice, knee_params, lasts (everyday | "
        "until_power_off | simulation), everyday_params, message"
    )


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


class StorageState(Open):
    state: Literal["ok", "read_only", "full", "unavailable", "delayed"]
    free_bytes: int | None = Field(None, description="free space of the database's disk, bytes")
    last_write_error: str | None = None
    journal: dict[str, Any] | None = Field(
        None,
        description="safety-path rows (e-stop, release) waiting for storage: pending, oldest_s "
        "(s), stalled, last_error; state is delayed while one waits longer than 1 s",
    )


class HealthOut(BaseModel):
    ok: bool = Field(description="the database can be read and written")
    storage: StorageState
