"""Typed models of the main stored records, as the Store returns them (``*_json`` columns
decoded, the suffix dropped): a session, an impedance update, a gait cycle, an event.

They are TypedDicts, so a row stays the plain JSON-ready mapping the API and the exports
serve, while mypy checks every key a caller reads. tests/app/storage/test_typed_rows.py checks
each model against the migrated schema, so a column added in a migration must be added here.
"""

from typing import Any, NotRequired, TypedDict

ParamMapping = dict[str, dict[str, float]]
"""Phase name -> {"k_nm_per_deg", "theta_e_deg", "c_nms_per_deg"} (ImpedanceParams.to_mapping)."""


class SessionSummary(TypedDict):
    """One row of the session list (table ``sessions``, without spec, engine and owner)."""

    id: str
    patient_id: str
    visit_id: str | None  # the visit (appointment) it belongs to, app.storage.visitstore
    mode: str
    state: str  # an app.session.vocabulary.SessionState value
    reason: str | None
    update_index: int  # impedance updates committed so far
    created_by: str
    created_at: float  # Unix time (s)
    updated_at: float  # Unix time (s)
    started_at: float | None  # Unix time (s)
    ended_at: float | None  # Unix time (s)


class SessionRow(SessionSummary):
    """A whole session row; ``engine`` (the resumable engine snapshot) only on request."""

    spec: dict[str, Any]  # the validated SessionSpec as a mapping
    owner_pid: int | None  # the process running it, while it runs
    owner_host: str | None
    engine: NotRequired[dict[str, Any] | None]


class UpdateRow(TypedDict):
    """One committed impedance update (table ``impedance_updates``)."""

    session_id: str
    update_index: int
    phases: dict[str, dict[str, Any]]  # phase -> features, errors, state x, action u, ...
    params: ParamMapping  # the parameters in force after the update
    proposed: ParamMapping | None  # what approve mode proposed, when it did
    created_at: float  # Unix time (s)


class CycleRow(TypedDict):
    """One stored gait cycle (table ``gait_cycles``), samples at the plant's rate."""

    id: int
    session_id: str
    update_index: int
    cycle_index: int
    duration_s: float
    flags: list[str]
    t_s: list[float]
    knee_angle_deg: list[float]
    knee_velocity_deg_s: list[float]
    load_n: list[float]
    phase: list[int]  # FSM phase index per sample (0 STF, 1 STE, 2 SWF, 3 SWE)
    body_weight_n: float
    t_end_wall_s: float  # wall-clock end of the cycle (Unix time, s)


class EventRow(TypedDict):
    """One session event (table ``events``)."""

    id: int
    session_id: str
    update_index: int
    kind: str  # an app.session.vocabulary.EventKind value
    phase: str | None
    actor: str
    message: str
    details: dict[str, Any]
    created_at: float  # Unix time (s)


class SafetyView(TypedDict):
    """The link / latch indicator of a session (docs/dev/stream-messages.md `safety`)."""

    link: str | None  # "linked" | "lost" | None (no plant in this process)
    latched: bool
    confirmed: bool | None  # whether the plant confirmed the latch (None when not latched)
    release_params: ParamMapping | None  # what a release sets the knee to
    latch: str | None  # opaque id of the latch in force; a release must name it
    storage: dict[str, Any] | None  # rows waiting for storage (app.session.journal), or None
    stop_capability: str  # sends this session's e-stop (header X-Kneetune-Stop), nothing else


class SessionView(SessionRow):
    """A session as the API serves it: the stored row joined with what the running process
    knows (app.session.manager.SessionManager.get)."""

    live: bool  # run by this process now
    knee_params: ParamMapping | None  # in force at the knee
    safety: SafetyView
    proposed: ParamMapping | None  # the proposal waiting in approve mode
    proposal: dict[str, Any] | None  # the proposal with its explanation (app.session.proposal)
    approve_mode: bool
    params: ParamMapping | None  # the engine's parameters, while it runs
    twin: dict[str, Any] | None  # the virtual twin warm start (SessionManager.twin_of)
    state_kinds: dict[str, dict[str, Any]]  # per phase, StateKind.describe (what the UI draws)


class EstopReply(SessionView):
    """The emergency stop's answer: the session, plus whether the plant confirmed the latch."""

    estop: dict[str, Any]  # confirmed, acked_at_wall_s (Unix s), plant_ack_ms (ms)
