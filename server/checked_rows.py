"""Stored rows checked against their response model before they leave the server.

A list skips (and logs) a row that does not fit its documented shape, so one bad row never
breaks the list for everyone; a single read of such a row is a 409 problem naming it
(StoredRowError) instead of a 500.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from app.errors import StoredRowError

log = logging.getLogger("kneetune.server")
M = TypeVar("M", bound=BaseModel)


def valid_rows(model: type[BaseModel], rows: Iterable[Any], what: str) -> list[Any]:
    """The rows that validate as model (dicts or objects as given); the others are logged."""
    out = []
    for r in rows:
        try:
            model.model_validate(r)
        except ValidationError as e:
            rid = r.get("id") if isinstance(r, dict) else getattr(r, "id", None)
            log.error("skipped stored %s %r: %s", what, rid, e.errors()[:3])
            continue
        out.append(r)
    return out


def valid_row(model: type[M], row: Any, what: str) -> M:
    """The row as model, or StoredRowError naming it when it does not fit."""
    try:
        return model.model_validate(row)
    except ValidationError as e:
        rid = row.get("id") if isinstance(row, dict) else getattr(row, "id", None)
        log.error("stored %s %r does not fit its schema: %s", what, rid, e.errors()[:3])
        raise StoredRowError(
            f"the stored {what} {rid!r} cannot be read (a value outside the schema)",
            field=f"{what}_id",
            fix="delete it, or restore it from an export; the server log names the fault",
        ) from None
