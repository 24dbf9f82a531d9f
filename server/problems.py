"""One JSON problem shape (RFC 9457 style) for every error the API returns.

Shape: {"type", "title", "status", "detail", "code", "field", "fix", "errors"} served as
application/problem+json. Domain errors from app/ (KneetuneError and its subclasses), plant
errors, validation errors, unknown routes (404), wrong methods (405), oversized bodies (413)
and unexpected failures (500) all pass through here, so a client parses one shape.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError, ResponseValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.errors import KneetuneError
from plant.types import OutOfBoundsError, PlantError, UnknownPhaseError

log = logging.getLogger("kneetune.server")

PROBLEM_MEDIA = "application/problem+json"

_TITLES = {
    400: "Bad request",
    401: "Not authenticated",
    403: "Forbidden",
    404: "Not found",
    405: "Method not allowed",
    409: "Conflict",
    413: "Request too large",
    415: "Unsupported media type",
    422: "Invalid input",
    429: "Too many attempts",
    500: "Internal error",
    503: "Unavailable",
}

_STATUS_BY_CLASS = {
    "NotFoundError": 404,
    "InvalidInputError": 422,
    "ConflictError": 409,
    "AuthError": 401,
    "ForbiddenError": 403,
    "StoredRowError": 409,
    "StorageError": 503,
}


class ApiError(Exception):
    """An error raised by the server layer itself, carrying its HTTP status."""

    def __init__(
        self,
        status: int,
        code: str,
        detail: str,
        *,
        field: str | None = None,
        fix: str = "",
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail, self.field, self.fix = status, code, detail, field, fix
        self.headers = headers


def problem(
    status: int,
    code: str,
    detail: str,
    *,
    field: str | None = None,
    fix: str = "",
    errors: list[dict[str, Any]] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    """Build the problem response."""
    body = {
        "type": f"/problems/{code}",
        "title": _TITLES.get(status, "Error"),
        "status": status,
        "detail": detail,
        "code": code,
        "field": field,
        "fix": fix,
        "errors": errors or [],
    }
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA, headers=headers)


def status_of(exc: KneetuneError) -> int:
    """HTTP status of a domain error, by its class (or the closest base class)."""
    for cls in type(exc).__mro__:
        if cls.__name__ in _STATUS_BY_CLASS:
            return _STATUS_BY_CLASS[cls.__name__]
    return 400


_SOURCES = {"body", "query", "path", "header", "cookie"}
_SECRET_PARTS = ("password", "pairing_key", "token", "secret")
_LABELS = {
    "body_mass_kg": "body mass (kg)",
    "height_m": "height (m)",
    "cadence_steps_per_min": "cadence (steps/min)",
    "k_nm_per_deg": "K (Nm/deg)",
    "theta_e_deg": "θe (deg)",
    "c_nms_per_deg": "C (Nm s/deg)",
    "max_updates": "most tuning steps",
    "initial_params": "initial parameters",
}
_UNITS = {"kg": "kg", "m": "m", "deg": "deg", "s": "s", "pct": "%", "ms": "ms", "n": "N"}


def _field(loc: tuple[Any, ...] | list[Any]) -> str:
    """The field's path inside what was sent, without FastAPI's 'body' / 'query' prefix."""
    parts = [str(p) for p in loc]
    if len(parts) > 1 and parts[0] in _SOURCES:
        parts = parts[1:]
    return ".".join(parts)


def field_label(field: str) -> str:
    """A field path in words: 'initial_params.STF.k_nm_per_deg' -> 'initial parameters, STF,
    K (Nm/deg)'; 'pace_x' -> 'pace x'; a unit suffix in brackets ('step_length_m' -> 'step
    length (m)')."""
    words = []
    for part in field.split("."):
        if part in _LABELS:
            words.append(_LABELS[part])
            continue
        head, _, unit = part.rpartition("_")
        if head and unit in _UNITS:
            words.append(f"{head.replace('_', ' ')} ({_UNITS[unit]})")
        else:
            words.append(part.replace("_", " "))
    return ", ".join(w for w in words if w)


def _secret(field: str) -> bool:
    return any(s in field.lower() for s in _SECRET_PARTS)


def _message(e: Any) -> str:
    """A pydantic error in words for a person (its limit from ctx), never its raw template."""
    kind = str(e.get("type", ""))
    ctx = e.get("ctx") or {}
    words = {
        "missing": "is required",
        "string_too_short": f"needs at least {ctx.get('min_length')} characters",
        "string_too_long": f"can have at most {ctx.get('max_length')} characters",
        "too_short": f"needs at least {ctx.get('min_length')} entries",
        "too_long": f"can have at most {ctx.get('max_length')} entries",
        "greater_than_equal": f"must be at least {ctx.get('ge')}",
        "greater_than": f"must be more than {ctx.get('gt')}",
        "less_than_equal": f"must be at most {ctx.get('le')}",
        "less_than": f"must be less than {ctx.get('lt')}",
        "finite_number": "must be a finite number",
        "float_parsing": "must be a number",
        "float_type": "must be a number",
        "int_parsing": "must be a whole number",
        "int_type": "must be a whole number",
        "int_from_float": "must be a whole number",
        "bool_parsing": "must be true or false",
        "bool_type": "must be true or false",
        "string_type": "must be text",
        "literal_error": f"must be one of {ctx.get('expected')}",
        "enum": f"must be one of {ctx.get('expected')}",
        "extra_forbidden": "is not a known field: remove it or check its spelling",
        "json_invalid": "the request is not valid JSON",
        "dict_type": "must be an object of named fields",
        "list_type": "must be a list",
    }
    if kind in words:
        return words[kind]
    msg = str(e.get("msg", "invalid"))
    for prefix in ("Value error, ", "Assertion failed, "):
        msg = msg.removeprefix(prefix)
    return msg[:1].lower() + msg[1:]


def _validation_errors(errs: list[Any]) -> list[dict[str, Any]]:
    out = []
    for e in errs:
        field = _field(e.get("loc", ()))
        message = _message(e)
        given = e.get("input")
        if (
            isinstance(given, (str, int, float))
            and not isinstance(given, bool)
            and not _secret(field)
            and e.get("type") != "missing"
        ):
            message += f" (got {str(given)[:40]!r})"  # a scalar input is named, cut short
        out.append({"field": field, "message": message, "type": str(e.get("type", ""))})
    return out


def _validation_problem(errs: list[dict[str, Any]]) -> JSONResponse:
    first = errs[0] if errs else {"field": None, "message": "invalid input"}
    detail = (
        "; ".join(
            f"{field_label(e['field'])} {e['message']}" if e["field"] else e["message"]
            for e in errs[:5]
        )
        or "invalid input"
    )
    return problem(
        422,
        "validation_error",
        detail,
        field=first["field"] or None,
        fix="correct the named field(s) and send the request again",
        errors=errs,
    )


def allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at this request's path (several routes may share a
    path, one per method), HEAD with GET: the Allow header of a 405."""
    from starlette.routing import Match

    methods: set[str] = set()
    for method in ("GET", "POST", "PUT", "PATCH", "DELETE"):
        scope = {**request.scope, "method": method}
        if any(r.matches(scope)[0] == Match.FULL for r in request.app.router.routes):
            methods.add(method)
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


def install(app: FastAPI) -> None:
    """Register the handlers that turn every exception into the problem shape."""

    @app.exception_handler(ApiError)
    async def _api(_: Request, exc: ApiError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else {}
        headers |= exc.headers or {}
        return problem(
            exc.status, exc.code, exc.detail, field=exc.field, fix=exc.fix, headers=headers or None
        )

    @app.exception_handler(KneetuneError)
    async def _domain(_: Request, exc: KneetuneError) -> JSONResponse:
        status = status_of(exc)
        headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
        return problem(
            status,
            str(getattr(exc, "code", "error")),
            str(getattr(exc, "message", exc)),
            field=getattr(exc, "field", None),
            fix=str(getattr(exc, "fix", "") or ""),
            headers=headers,
        )

    @app.exception_handler(OutOfBoundsError)
    async def _bounds(_: Request, exc: OutOfBoundsError) -> JSONResponse:
        return problem(
            422,
            "out_of_bounds",
            str(exc),
            field="params",
            fix="choose values inside the bounds shown by GET /api/catalog",
        )

    @app.exception_handler(UnknownPhaseError)
    async def _phase(_: Request, exc: UnknownPhaseError) -> JSONResponse:
        return problem(
            422, "unknown_phase", str(exc), field="phase", fix="use one of STF, STE, SWF, SWE"
        )

    @app.exception_handler(PlantError)
    async def _plant(_: Request, exc: PlantError) -> JSONResponse:
        return problem(409, "plant_error", str(exc), fix="check the plant and try again")

    @app.exception_handler(ResponseValidationError)
    async def _response_validation(request: Request, exc: ResponseValidationError) -> JSONResponse:
        log.error(
            "response of %s %s failed validation: %s",
            request.method,
            request.url.path,
            exc.errors(),
        )
        return problem(
            500,
            "internal_error",
            "the server built an invalid response",
            fix="report it with the time of the request",
        )

    @app.exception_handler(RequestValidationError)
    async def _req_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return _validation_problem(_validation_errors(list(exc.errors())))

    @app.exception_handler(ValidationError)
    async def _validation(_: Request, exc: ValidationError) -> JSONResponse:
        return _validation_problem(_validation_errors(list(exc.errors())))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed", 413: "too_large"}.get(
            exc.status_code, "http_error"
        )
        detail = str(exc.detail)
        fix = ""
        if exc.status_code == 404:
            detail = f"no route {request.method} {request.url.path}"
            fix = "see /docs for the routes"
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            allowed = allowed_methods(request)
            headers["Allow"] = ", ".join(allowed)
            detail = f"method {request.method} not allowed on {request.url.path}"
            fix = f"use {', '.join(allowed)}"
        return problem(exc.status_code, code, detail, fix=fix, headers=headers or None)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem(
            500,
            "internal_error",
            "the server failed to handle this request",
            fix="retry; if it persists, report it with the time of the request",
        )
