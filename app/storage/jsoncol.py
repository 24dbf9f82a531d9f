"""JSON text columns: orjson encode/decode with exact float round trips, numpy allowed."""

from __future__ import annotations

import json
import re
from typing import Any

import orjson

from app.bus import encode

_BIG_INT = re.compile(r"\d{19,}")


def dumps(value: Any) -> str:
    """Serialise to JSON text (numpy arrays and scalars allowed); floats round-trip exactly.

    Integers beyond 64 bits (a PCG64 generator state) fall back to the standard library.
    """
    try:
        return encode(value).decode()
    except TypeError:
        return json.dumps(value, default=_plain, separators=(",", ":"))


def _plain(obj: Any) -> Any:
    return orjson.loads(encode(obj))


def loads(text: str | bytes | None) -> Any:
    """Parse JSON text; None stays None."""
    if text is None:
        return None
    raw = text.decode() if isinstance(text, bytes) else text
    if _BIG_INT.search(raw):  # orjson would turn integers beyond 64 bits into floats
        return json.loads(raw)
    return orjson.loads(raw)


def decode_row(row: dict[str, Any]) -> dict[str, Any]:
    """Replace every ``<name>_json`` column by ``<name>`` holding the decoded value."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        if key.endswith("_json"):
            out[key[: -len("_json")]] = loads(value)
        else:
            out[key] = value
    return out
