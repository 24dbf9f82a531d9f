"""The OpenAPI document, made to say what the server does (checked by schemathesis with every
check in tests/server/test_fuzz.py).

On top of what FastAPI derives from the routes and models:

- every error response (4xx, 5xx) is served as application/problem+json in the one Problem
  shape (server/problems.py), and is documented so, with the statuses each route can give:
  401 and 403 where a login is needed, 422 for invalid input, 409 for a wrong state or an
  unreadable stored row, 413 for large bodies, 503 when the storage is unusable, and 400 and
  429 (login throttle, with Retry-After) on login and token;
- securitySchemes: a bearer token (POST /api/auth/token) and the browser's session cookie;
  every operation needs one of them except the public ones (login, token, health);
- OpenAPI links from the responses that create a session (and a patient, a user) to the
  operations on it, so a stateful client (schemathesis) reaches start, approve, reject,
  approve-mode, override and the rest with a real id;
- the binary media types of the export downloads.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from server.problems import PROBLEM_MEDIA

PUBLIC_OPERATIONS = frozenset({"login", "token", "health"})
_PROBLEM_REF = {"$ref": "#/components/schemas/Problem"}
_STATUS_TEXT = {
    400: "malformed request",
    401: "not logged in, or wrong credentials",
    403: "role not allowed, or a cookie request from another site",
    404: "no such resource",
    409: "wrong state, or a stored row that cannot be read",
    413: "body too large",
    422: "invalid input",
    429: "too many failed logins: slowed down (see Retry-After)",
    503: "storage unusable (read-only, full or unavailable)",
}
_BINARY = {"type": "string", "format": "binary"}
_DOWNLOADS = {
    "export_json": "application/json",
    "export_zip": "application/zip",
    "export_rrd": "application/octet-stream",
}
_SESSION_OPS = (
    "get_session", "start", "pause", "resume", "stop", "estop", "approve", "reject",
    "override", "approve_mode", "updates", "events", "audit", "export_json", "export_zip",
    "export_rrd", "viewer",
)  # fmt: skip
_LINKS: dict[str, tuple[str, tuple[str, ...]]] = {
    # operation whose success response links: (parameter name, operations it links to)
    "create_session": ("session_id", _SESSION_OPS),
    "start": ("session_id", _SESSION_OPS),
    "resume": ("session_id", ("approve", "reject", "override", "approve_mode", "pause")),
    "approve_mode": ("session_id", ("approve", "reject", "override", "get_session")),
    "create_patient": (
        "patient_id", ("get_patient", "update_patient", "delete_patient", "patient_sessions")
    ),
    "create_user": ("user_id", ("update_user",)),
}  # fmt: skip


def _short(operation_id: str) -> str:
    """FastAPI's operation ids start with the function name: the part before _api_."""
    return operation_id.split("_api_")[0]


def build(app: FastAPI, cookie_name: str) -> dict[str, Any]:
    """The OpenAPI document of app with the additions above."""
    doc = get_openapi(
        title=app.title,
        version=app.version,
        summary=app.summary,
        routes=app.routes,
    )
    comps = doc.setdefault("components", {})
    comps["securitySchemes"] = {
        "bearerAuth": {"type": "http", "scheme": "bearer",
                       "description": "token from POST /api/auth/token"},
        "cookieAuth": {"type": "apiKey", "in": "cookie", "name": cookie_name,
                       "description": "session cookie set by POST /api/auth/login"},
    }  # fmt: skip
    ids: dict[str, str] = {}
    for ops in doc["paths"].values():
        for op in ops.values():
            ids[_short(op["operationId"])] = op["operationId"]
    for ops in doc["paths"].values():
        for op in ops.values():
            name = _short(op["operationId"])
            _errors(op, name)
            if name in _DOWNLOADS:
                media = _DOWNLOADS[name]
                schema = {"type": "object"} if media == "application/json" else _BINARY
                op["responses"]["200"]["content"] = {media: {"schema": schema}}
            if name in _LINKS:
                param, targets = _LINKS[name]
                ok = next(s for s in op["responses"] if s.startswith("2"))
                links = {
                    t: {"operationId": ids[t], "parameters": {param: "$response.body#/id"}}
                    for t in targets
                    if t in ids
                }
                if name == "create_patient":  # a session of the new patient
                    links["create_session"] = {
                        "operationId": ids["create_session"],
                        "requestBody": {"patient_id": "$response.body#/id"},
                    }
                op["responses"][ok]["links"] = links
    return doc


def _errors(op: dict[str, Any], name: str) -> None:
    public = name in PUBLIC_OPERATIONS
    op["security"] = [] if public else [{"bearerAuth": []}, {"cookieAuth": []}]
    statuses = {int(s) for s in op["responses"] if s.isdigit() and int(s) >= 400}
    statuses |= {503}
    if name in ("login", "token"):
        statuses |= {400, 429}
        statuses.discard(403)  # public and Origin-free: never forbidden
        op["responses"].pop("403", None)
    elif name == "health":
        statuses = {503}
    for status in sorted(statuses):
        resp = op["responses"].setdefault(str(status), {})
        resp["description"] = resp.get("description") or _STATUS_TEXT.get(status, "error")
        if status == 503 and name == "health":
            continue  # health answers its own JSON body (ok, storage)
        resp["content"] = {PROBLEM_MEDIA: {"schema": _PROBLEM_REF}}
        if status == 429:
            resp["headers"] = {"Retry-After": {"schema": {"type": "integer"},
                                               "description": "seconds to wait"}}  # fmt: skip
        if status == 401:
            resp["headers"] = {"WWW-Authenticate": {"schema": {"type": "string"}}}


def install(app: FastAPI, cookie_name: str) -> None:
    """Serve the document above at /openapi.json (built once, on first use)."""
    cache: dict[str, Any] = {}

    def openapi() -> dict[str, Any]:
        if not cache:
            cache.update(build(app, cookie_name))
        return cache

    app.openapi = openapi  # type: ignore[method-assign]
