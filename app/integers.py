"""JSON Schema integers for the pydantic models of the API (session specs, the clinical
record, the clinic's adjustments): a number without a fractional part is an integer, so the
integers a schema advertises are exactly the ones a model accepts."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BeforeValidator


def integral(v: Any) -> Any:
    """JSON Schema's integer: a number without a fractional part (1.0 counts, 1.5 and "1"
    do not), so that the schema's integers are exactly the accepted ones."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


Integer = Annotated[int, BeforeValidator(integral)]
