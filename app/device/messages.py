"""Device protocol v1 message schemas, validation and conversion to the shared plant types.

MESSAGE_TYPES maps every message type to its required fields and their kinds. Extra fields
are ignored (forward compatibility within a major version); a missing or mistyped required
field is rejected with ErrorCode.BAD_FIELD naming the field. Units are those of plant.types.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Final

import numpy as np

from app.device.errors import ErrorCode, ProtocolError
from plant.types import (
    PARAM_NAMES,
    PHASES,
    WIRE_FLAGS,
    GaitCycle,
    ImpedanceParams,
    ParamBounds,
    PlantError,
)

_PARAMS, _BOUNDS = "params", "bounds"
_INT, _NUM, _STR, _BOOL, _OBJ = "int", "num", "str", "bool", "obj"
_INTS, _NUMS, _STRS = "int_list", "num_list", "str_list"

MESSAGE_TYPES: Final[dict[str, dict[str, str]]] = {
    # client -> device
    "hello": {
        "versions": _INTS, "client_id": _STR, "client_nonce": _STR, "boot_id": _STR,
        "resume_from": _INT,
    },
    "param_set": {"seq": _INT, "params": _PARAMS},
    "reset_to_safe": {"seq": _INT},
    "stop": {"emergency": _BOOL, "reason": _STR},
    "resend": {"from_cycle": _INT, "to_cycle": _INT},
    "get_status": {},
    # capability everyday_set (section 11)
    "everyday_store": {"params": _PARAMS},
    "everyday_get": {},
    # device -> client
    "welcome": {
        "version": _INT, "device_id": _STR, "firmware": _STR, "boot_id": _STR,
        "client_nonce": _STR, "device_nonce": _STR, "bounds": _BOUNDS, "safe_params": _PARAMS,
        "units": _OBJ, "capabilities": _STRS, "sample_rate_hz": _NUM,
        "heartbeat_interval_ms": _INT, "heartbeat_timeout_ms": _INT, "state": _STR,
        "latched": _BOOL, "applied_seq": _INT, "last_seq": _INT, "params": _PARAMS,
        "next_cycle": _INT,
    },
    "param_ack": {"seq": _INT, "accepted": _BOOL, "applied_seq": _INT},
    "stop_ack": {"ref_n": _INT, "emergency": _BOOL, "latched": _BOOL, "state": _STR},
    "cycle": {
        "index": _INT, "param_seq": _INT, "t_s": _NUMS, "knee_angle_deg": _NUMS,
        "knee_velocity_deg_s": _NUMS, "load_n": _NUMS, "phase": _INTS, "duration_s": _NUM,
        "flags": _STRS, "body_weight_n": _NUM,
    },
    "status": {
        "state": _STR, "latched": _BOOL, "applied_seq": _INT, "params": _PARAMS,
        "next_cycle": _INT,
    },
    "fault": {"code": _STR, "detail": _STR, "fatal": _BOOL},
    "everyday": {"ref_n": _INT, "accepted": _BOOL},  # + params (or null); code, detail
    # both directions
    "heartbeat": {"t_ms": _INT},
    "error": {"code": _STR, "detail": _STR, "ref_n": _INT},
}  # fmt: skip

DEVICE_STATES: Final[tuple[str, ...]] = ("idle", "walking", "stopped", "estopped")
CLIENT_TYPES: Final[frozenset[str]] = frozenset(
    {"hello", "param_set", "reset_to_safe", "stop", "resend", "get_status", "heartbeat", "error",
     "everyday_store", "everyday_get"}
)  # fmt: skip
DEVICE_TYPES: Final[frozenset[str]] = frozenset(
    {"welcome", "param_ack", "stop_ack", "cycle", "status", "fault", "heartbeat", "error",
     "everyday"}
)  # fmt: skip
OPTIONAL_PARAMS: Final[dict[str, str]] = {"welcome": "everyday_params", "everyday": "params"}
"""Fields of capability everyday_set that are a params object or null when present."""


def _bad(field: str, why: str) -> ProtocolError:
    return ProtocolError(ErrorCode.BAD_FIELD, f"{field}: {why}", field)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _check_table(
    field: str, v: Any, valid: Callable[[Any], bool], why: Callable[[Any], str]
) -> None:
    """A {phase: {parameter: value}} object with exactly the 4 phases and 3 parameters."""
    if not isinstance(v, dict) or set(v) != set(PHASES):
        raise _bad(field, f"need an object with exactly the phases {', '.join(PHASES)}")
    for p in PHASES:
        row = v[p]
        if not isinstance(row, dict) or set(row) != set(PARAM_NAMES):
            raise _bad(f"{field}.{p}", f"need exactly {', '.join(PARAM_NAMES)}")
        for k in PARAM_NAMES:
            if not valid(row[k]):
                raise _bad(f"{field}.{p}.{k}", why(row[k]))


def validate_params(field: str, v: Any) -> None:
    """Raise ProtocolError(BAD_FIELD) unless v is a params object (4 phases x 3 numbers)."""
    _check_params(field, v)


def _check_params(field: str, v: Any) -> None:
    _check_table(field, v, _is_num, lambda x: f"{x!r} is not a finite number")


def _is_range(pair: Any) -> bool:
    return isinstance(pair, list) and len(pair) == 2 and all(map(_is_num, pair))


def _check_bounds(field: str, v: Any) -> None:
    _check_table(field, v, _is_range, lambda _: "need [lower, upper] finite numbers")
    for p in PHASES:
        for k in PARAM_NAMES:
            lo, hi = v[p][k]
            if lo > hi:
                raise _bad(f"{field}.{p}.{k}", f"lower {lo} > upper {hi}")


def _check_kind(field: str, kind: str, v: Any) -> None:
    ok = True
    if kind == _INT:
        ok = _is_int(v) and v >= 0
    elif kind == _NUM:
        ok = _is_num(v)
    elif kind == _STR:
        ok = isinstance(v, str)
    elif kind == _BOOL:
        ok = isinstance(v, bool)
    elif kind == _OBJ:
        ok = isinstance(v, dict)
    elif kind == _INTS:
        ok = isinstance(v, list) and all(_is_int(x) for x in v)
    elif kind == _NUMS:
        ok = isinstance(v, list) and all(_is_num(x) for x in v)
    elif kind == _STRS:
        ok = isinstance(v, list) and all(isinstance(x, str) for x in v)
    elif kind == _PARAMS:
        _check_params(field, v)
    elif kind == _BOUNDS:
        _check_bounds(field, v)
    if not ok:
        raise _bad(field, f"{str(v)[:60]!r} is not a valid {kind.replace('_', ' ')}")


def _check_cycle(msg: dict[str, Any]) -> None:
    n = len(msg["t_s"])
    for f in ("knee_angle_deg", "knee_velocity_deg_s", "load_n", "phase"):
        if len(msg[f]) != n:
            raise _bad(f, f"has {len(msg[f])} samples, t_s has {n}")
    if n < 2:
        raise _bad("t_s", "a cycle needs at least 2 samples")
    if any(b <= a for a, b in zip(msg["t_s"], msg["t_s"][1:], strict=False)):
        raise _bad("t_s", "timestamps must be strictly increasing")
    if any(not 0 <= p < len(PHASES) for p in msg["phase"]):
        raise _bad("phase", f"labels must be 0..{len(PHASES) - 1} ({', '.join(PHASES)})")
    unknown = set(msg["flags"]) - set(WIRE_FLAGS)
    if unknown:
        raise _bad("flags", f"unknown {sorted(unknown)}; use a subset of {list(WIRE_FLAGS)}")
    if msg["duration_s"] <= 0:
        raise _bad("duration_s", "must be > 0 s")


def validate(msg: dict[str, Any], allowed: frozenset[str] | None = None) -> dict[str, Any]:
    """Check the fields of an enveloped message; returns it unchanged or raises
    ProtocolError. `allowed` restricts the types a receiver accepts (its direction)."""
    type_ = msg["type"]
    if allowed is not None and type_ not in allowed:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"{type_!r} is not sent this way", "type")
    for field, kind in MESSAGE_TYPES[type_].items():
        if field not in msg:
            raise _bad(field, f"required in {type_}")
        _check_kind(field, kind, msg[field])
    if type_ == "cycle":
        _check_cycle(msg)
    opt = OPTIONAL_PARAMS.get(type_)
    if opt is not None and msg.get(opt) is not None:
        _check_params(opt, msg[opt])
    if type_ in ("welcome", "status", "heartbeat") and "state" in msg:
        if msg["state"] not in DEVICE_STATES:
            raise _bad("state", f"{msg['state']!r}; use one of {', '.join(DEVICE_STATES)}")
    return msg


def params_from_wire(v: dict[str, Any]) -> ImpedanceParams:
    """ImpedanceParams from a validated `params` field."""
    try:
        return ImpedanceParams.from_mapping(v)
    except (PlantError, ValueError, KeyError) as e:
        raise _bad("params", str(e)) from None


def bounds_from_wire(v: dict[str, Any]) -> ParamBounds:
    """ParamBounds from a validated `bounds` field ({phase: {param: [lo, hi]}})."""
    lower = tuple(tuple(float(v[p][k][0]) for k in PARAM_NAMES) for p in PHASES)
    upper = tuple(tuple(float(v[p][k][1]) for k in PARAM_NAMES) for p in PHASES)
    return ParamBounds(lower=lower, upper=upper)  # type: ignore[arg-type]


def cycle_to_wire(cycle: GaitCycle, index: int, param_seq: int) -> dict[str, Any]:
    """The fields of a `cycle` message for one GaitCycle (poses are not transmitted)."""
    return {
        "index": index,
        "param_seq": param_seq,
        "t_s": np.asarray(cycle.t_s, dtype=np.float64).tolist(),
        "knee_angle_deg": np.asarray(cycle.knee_angle_deg, dtype=np.float64).tolist(),
        "knee_velocity_deg_s": np.asarray(cycle.knee_velocity_deg_s, dtype=np.float64).tolist(),
        "load_n": np.asarray(cycle.load_n, dtype=np.float64).tolist(),
        "phase": np.asarray(cycle.phase, dtype=np.int64).tolist(),
        "duration_s": float(cycle.duration_s),
        "flags": sorted(cycle.flags),
        "body_weight_n": float(cycle.body_weight_n),
    }


def cycle_from_wire(msg: dict[str, Any], index: int | None = None) -> GaitCycle:
    """GaitCycle from a validated `cycle` message; `index` overrides the device's index."""
    return GaitCycle(
        index=int(msg["index"] if index is None else index),
        t_s=np.asarray(msg["t_s"], dtype=np.float64),
        knee_angle_deg=np.asarray(msg["knee_angle_deg"], dtype=np.float64),
        knee_velocity_deg_s=np.asarray(msg["knee_velocity_deg_s"], dtype=np.float64),
        load_n=np.asarray(msg["load_n"], dtype=np.float64),
        phase=np.asarray(msg["phase"], dtype=np.int8),
        duration_s=float(msg["duration_s"]),
        flags=frozenset(msg["flags"]),
        body_weight_n=float(msg["body_weight_n"]),
    )
