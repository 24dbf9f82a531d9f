"""JSON text columns: orjson encode/decode with exact float round trips, numpy allowed."""

from __future__ import annotations

import json
import re
from typing import Any

import orjson

from app.bus import encode
from app.errors import InvalidInputError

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


FREE_JSON_MAX_DEPTH = 16
"""Deepest nesting (objects and arrays) of a free-form JSON field such as a patient's data."""
FREE_JSON_MAX_BYTES = 64 * 1024
"""Largest serialised free-form JSON field in bytes."""


def check_free_json(
    value: Any,
    field: str = "data",
    max_depth: int = FREE_JSON_MAX_DEPTH,
    max_bytes: int = FREE_JSON_MAX_BYTES,
    big_ints: bool = True,
) -> Any:
    """Return value if it is plain JSON that stores and reads back unchanged: objects with
    string keys, arrays, strings without lone surrogates (valid Unicode), finite numbers,
    booleans and null, at most max_depth deep and max_bytes long once serialised; integers of
    any size (stored exactly, see dumps/loads) unless big_ints is False. Raises
    InvalidInputError naming the offending path otherwise (iterative: no recursion limit)."""

    def bad(path: str, what: str, fix: str) -> InvalidInputError:
        return InvalidInputError(f"{path}: {what}", field=path, fix=fix)

    stack: list[tuple[Any, str, int]] = [(value, field, 0)]
    while stack:
        v, path, depth = stack.pop()
        if isinstance(v, str):
            try:
                v.encode("utf-8")
            except UnicodeEncodeError:
                raise bad(path, "text is not valid Unicode (lone surrogate)",
                          "send valid UTF-8 text") from None  # fmt: skip
        elif isinstance(v, bool) or v is None:
            pass
        elif isinstance(v, int):
            if not big_ints and not -(2**63) <= v < 2**63:
                raise bad(path, "integer beyond 64 bits", "send a smaller number")
        elif isinstance(v, float):
            if v != v or v in (float("inf"), float("-inf")):
                raise bad(path, "number is not finite (NaN or Infinity)", "send a finite number")
        elif isinstance(v, (dict, list)):
            if depth >= max_depth:
                raise bad(path, f"nested deeper than {max_depth} levels", "flatten the data")
            items = v.items() if isinstance(v, dict) else enumerate(v)
            for k, item in items:
                if isinstance(v, dict):
                    if not isinstance(k, str):
                        raise bad(path, "object keys must be strings", "use string keys")
                    try:
                        k.encode("utf-8")
                    except UnicodeEncodeError:
                        raise bad(path, "key is not valid Unicode (lone surrogate)",
                                  "send valid UTF-8 text") from None  # fmt: skip
                stack.append((item, f"{path}.{k}" if isinstance(v, dict) else f"{path}[{k}]",
                              depth + 1))  # fmt: skip
        else:
            raise bad(path, f"{type(v).__name__} is not a JSON value", "send plain JSON")
    size = len(dumps(value))
    if size > max_bytes:
        raise bad(field, f"{size} bytes once serialised, above {max_bytes}", "send less data")
    return value
