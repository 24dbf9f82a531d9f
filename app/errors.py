"""Typed domain errors of the application layer.

Every error carries a machine-readable ``code``, the offending ``field`` (or None) and a
``fix`` that tells the user what to do. server/ maps the classes to HTTP statuses
(NotFoundError 404, InvalidInputError 422, ConflictError 409, AuthError 401,
ForbiddenError 403, StoredRowError 409, StorageError 503, any other KneetuneError 400);
nothing else in app/ knows about HTTP.

KneetuneError is one of the two roots of every error the product raises; the other is
plant.types.PlantError, for what a plant (the sim, the device link) raises. The pure layers
below app/ raise ValueError or KeyError subclasses for bad input (docs/dev/architecture.md
"Errors").
"""

from __future__ import annotations

from typing import Any


class KneetuneError(Exception):
    """Base of every application error: message, code, field and the fix."""

    code: str = "error"

    def __init__(
        self, message: str, *, field: str | None = None, fix: str = "", code: str | None = None
    ) -> None:
        super().__init__(message if not fix else f"{message} ({fix})")
        self.message = message
        self.field = field
        self.fix = fix
        if code is not None:
            self.code = code

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe view used by the server's problem shape and by the CLI."""
        return {"code": self.code, "message": self.message, "field": self.field, "fix": self.fix}


class NotFoundError(KneetuneError):
    """A named object (patient, session, policy, job) does not exist."""

    code = "not_found"


class InvalidInputError(KneetuneError):
    """Input failed validation (unknown phase, out-of-bounds parameters, corrupted file)."""

    code = "invalid_input"


class ConflictError(KneetuneError):
    """The request is valid but not in the object's current state (e.g. pause a stopped one)."""

    code = "conflict"


class AuthError(KneetuneError):
    """Missing or wrong credentials."""

    code = "unauthorized"


class ForbiddenError(KneetuneError):
    """Known credentials that do not allow this request (a clinician on an admin route, a
    write from another site's page, another session's stop capability)."""

    code = "forbidden"


class ImplausibleRunError(KneetuneError):
    """The plausibility gate refused IMPLAUSIBLE_IN_A_ROW gait cycles in a row
    (plant.plausibility): the session pauses with the reason."""

    code = "implausible_run"


class StoredRowError(KneetuneError):
    """A stored row cannot be read back (corrupt JSON, a value outside the schema): lists
    skip it and log it; reading that one object names it."""

    code = "unreadable_row"


class StorageError(KneetuneError):
    """The database cannot be used: missing, empty, corrupt, read-only or full."""

    code = "storage_unavailable"


class StorageFullError(StorageError):
    """A write failed because the disk (or the database's size limit) is full."""

    code = "storage_full"
