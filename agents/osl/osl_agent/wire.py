"""kneetune device protocol v1, device side: frames, tags, counters and message checks.

A small vendored implementation of docs/device-protocol.md (the agent never imports
kneetune). A frame is one binary WebSocket message: a 16-byte tag, the first 16 bytes of
HMAC-SHA256(key, payload), then a UTF-8 JSON object carrying `v`, `type` and `n` (the
sender's frame counter). hello and welcome are tagged with the pairing key, every later
frame with the session key derived from it and both nonces. Units of every quantity are
those of the protocol: K in Nm/deg, theta_e in deg, C in Nm s/deg, angles in deg.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import secrets
from collections import deque
from enum import StrEnum
from typing import Any, Final

PROTOCOL_VERSION: Final[int] = 1
SUBPROTOCOL: Final[str] = "kneetune.device.v1"
TAG_BYTES: Final[int] = 16
NONCE_BYTES: Final[int] = 16
MAX_FRAME_BYTES: Final[int] = 1 << 20
KDF_LABEL: Final[bytes] = b"kneetune/device/v1"

HEARTBEAT_INTERVAL_S: Final[float] = 0.2
"""The device sends a heartbeat at least this often (s)."""
HEARTBEAT_TIMEOUT_S: Final[float] = 1.0
"""No valid frame from the client for this long (s): the link is lost."""
HANDSHAKE_TIMEOUT_S: Final[float] = 5.0
"""The hello must arrive within this time (s) of the connection."""
CYCLE_BUFFER: Final[int] = 256
"""Completed cycles kept for `resend` and for the replay after a reconnection."""
RESEND_MAX: Final[int] = 16
"""At most this many cycles answer one resend (or the replay after a reconnection)."""

CLOSE_BAD_HELLO: Final[int] = 4400
CLOSE_AUTH_FAILED: Final[int] = 4401
CLOSE_REPLACED: Final[int] = 4409

PHASES: Final[tuple[str, str, str, str]] = ("STF", "STE", "SWF", "SWE")
PARAM_NAMES: Final[tuple[str, str, str]] = ("k_nm_per_deg", "theta_e_deg", "c_nms_per_deg")
CYCLE_FLAGS: Final[tuple[str, ...]] = ("incomplete", "fall", "fault", "missing_phase")
STATES: Final[tuple[str, ...]] = ("idle", "walking", "stopped", "estopped")
UNITS: Final[dict[str, str]] = {
    "k_nm_per_deg": "Nm/deg",
    "theta_e_deg": "deg",
    "c_nms_per_deg": "Nm s/deg",
    "knee_angle_deg": "deg",
    "knee_velocity_deg_s": "deg/s",
    "load_n": "N",
}


class ErrorCode(StrEnum):
    """Codes of `error` frames and refused `param_ack` frames (section 8 of the doc)."""

    MALFORMED = "MALFORMED"
    BAD_TAG = "BAD_TAG"
    BAD_VERSION = "BAD_VERSION"
    UNKNOWN_TYPE = "UNKNOWN_TYPE"
    BAD_FIELD = "BAD_FIELD"
    DUPLICATE = "DUPLICATE"
    OUT_OF_ORDER = "OUT_OF_ORDER"
    TOO_LARGE = "TOO_LARGE"
    AUTH_FAILED = "AUTH_FAILED"
    NOT_READY = "NOT_READY"
    OUT_OF_BOUNDS = "OUT_OF_BOUNDS"
    STALE_SEQ = "STALE_SEQ"
    ESTOPPED = "ESTOPPED"
    INTERNAL = "INTERNAL"


class ProtocolError(Exception):
    """A frame or message was rejected; `code` says why, `detail` names the field."""

    def __init__(self, code: ErrorCode, detail: str) -> None:
        super().__init__(f"{code.value}: {detail}")
        self.code = code
        self.detail = detail


# Fields each message the device receives must carry, and their kinds.
CLIENT_MESSAGES: Final[dict[str, dict[str, str]]] = {
    "hello": {
        "versions": "int_list",
        "client_id": "str",
        "client_nonce": "str",
        "boot_id": "str",
        "resume_from": "int",
    },
    "param_set": {"seq": "int", "params": "params"},
    "reset_to_safe": {"seq": "int"},
    "stop": {"emergency": "bool", "reason": "str"},
    "resend": {"from_cycle": "int", "to_cycle": "int"},
    "get_status": {},
    "everyday_store": {"params": "params"},  # capability everyday_set (osl_agent.everyday)
    "everyday_get": {},
    "heartbeat": {"t_ms": "int"},
    "error": {"code": "str", "detail": "str", "ref_n": "int"},
}
DEVICE_MESSAGES: Final[frozenset[str]] = frozenset(
    {"welcome", "param_ack", "stop_ack", "cycle", "status", "fault", "heartbeat", "error",
     "everyday"}
)  # fmt: skip
KNOWN_TYPES: Final[frozenset[str]] = frozenset(CLIENT_MESSAGES) | DEVICE_MESSAGES


def pairing_key_bytes(pairing_key: str) -> bytes:
    """The pairing key's UTF-8 bytes; the protocol needs at least 8 characters."""
    if len(pairing_key) < 8:
        raise ValueError("the pairing key must have at least 8 characters")
    return pairing_key.encode("utf-8")


def new_nonce() -> bytes:
    return secrets.token_bytes(NONCE_BYTES)


def derive_session_key(pairing_key: bytes, client_nonce: bytes, device_nonce: bytes) -> bytes:
    """K_s = HMAC-SHA256(K_pair, "kneetune/device/v1" || client_nonce || device_nonce)."""
    return hmac.new(pairing_key, KDF_LABEL + client_nonce + device_nonce, hashlib.sha256).digest()


def tag(key: bytes, payload: bytes) -> bytes:
    return hmac.new(key, payload, hashlib.sha256).digest()[:TAG_BYTES]


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def dumps(message: dict[str, Any]) -> bytes:
    """Compact JSON; floats print shortest-round-trip; NaN and infinities are refused."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")


def seal(key: bytes, message: dict[str, Any]) -> bytes:
    payload = dumps(message)
    return tag(key, payload) + payload


def unseal(key: bytes, frame: bytes) -> dict[str, Any]:
    """Length, tag, JSON object, `v`, `type` and `n` checks, in the doc's order."""
    if len(frame) <= TAG_BYTES:
        raise ProtocolError(ErrorCode.MALFORMED, f"frame of {len(frame)} bytes has no payload")
    if len(frame) > MAX_FRAME_BYTES:
        raise ProtocolError(ErrorCode.TOO_LARGE, f"frame of {len(frame)} bytes")
    got, payload = frame[:TAG_BYTES], frame[TAG_BYTES:]
    if not hmac.compare_digest(got, tag(key, payload)):
        raise ProtocolError(ErrorCode.BAD_TAG, "HMAC tag mismatch (corrupt frame or wrong key)")
    try:
        msg = json.loads(payload.decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError) as e:
        raise ProtocolError(ErrorCode.MALFORMED, f"payload is not UTF-8 JSON: {e}") from None
    if not isinstance(msg, dict):
        raise ProtocolError(ErrorCode.MALFORMED, "payload must be a JSON object")
    v = msg.get("v")
    if v != PROTOCOL_VERSION or isinstance(v, bool):
        raise ProtocolError(ErrorCode.BAD_VERSION, f"v={v!r}; this device speaks v=1")
    if msg.get("type") not in KNOWN_TYPES:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"type={msg.get('type')!r}")
    n = msg.get("n")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"n={n!r}: need an integer >= 1")
    return msg


class FrameCounter:
    """The peer's frame counter on one connection: duplicates and reordering are refused."""

    def __init__(self, window: int = 1024) -> None:
        self.highest = 0
        self.gaps = 0
        self._seen: deque[int] = deque(maxlen=window)
        self._seen_set: set[int] = set()

    def check(self, n: int) -> None:
        if n in self._seen_set:
            raise ProtocolError(ErrorCode.DUPLICATE, f"frame n={n} already received")
        if n < self.highest:
            raise ProtocolError(ErrorCode.OUT_OF_ORDER, f"frame n={n} after n={self.highest}")
        if n > self.highest + 1:
            self.gaps += n - self.highest - 1
        self.highest = n
        if len(self._seen) == self._seen.maxlen:
            self._seen_set.discard(self._seen[0])
        self._seen.append(n)
        self._seen_set.add(n)


class Sender:
    """Stamps `v` and the next frame counter `n` on outgoing messages of one connection."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.n = 0

    def frame(self, type_: str, fields: dict[str, Any]) -> bytes:
        self.n += 1
        return seal(self.key, {"v": PROTOCOL_VERSION, "type": type_, "n": self.n, **fields})


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _bad(field: str, why: str) -> ProtocolError:
    return ProtocolError(ErrorCode.BAD_FIELD, f"{field}: {why}")


def check_params_field(field: str, v: Any) -> None:
    """A {phase: {parameter: finite number}} object with exactly 4 phases x 3 parameters."""
    if not isinstance(v, dict) or set(v) != set(PHASES):
        raise _bad(field, f"need an object with exactly the phases {', '.join(PHASES)}")
    for p in PHASES:
        row = v[p]
        if not isinstance(row, dict) or set(row) != set(PARAM_NAMES):
            raise _bad(f"{field}.{p}", f"need exactly {', '.join(PARAM_NAMES)}")
        for k in PARAM_NAMES:
            if not _is_num(row[k]):
                raise _bad(f"{field}.{p}.{k}", f"{row[k]!r} is not a finite number")


_KIND_OK = {
    "int": lambda v: _is_int(v) and v >= 0,
    "str": lambda v: isinstance(v, str),
    "bool": lambda v: isinstance(v, bool),
    "int_list": lambda v: isinstance(v, list) and all(_is_int(x) for x in v),
}


def validate_client(msg: dict[str, Any]) -> dict[str, Any]:
    """Field checks of a message the device receives; device-bound types only."""
    type_ = msg["type"]
    if type_ not in CLIENT_MESSAGES:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"{type_!r} is not sent to a device")
    for field, kind in CLIENT_MESSAGES[type_].items():
        if field not in msg:
            raise _bad(field, f"required in {type_}")
        if kind == "params":
            check_params_field(field, msg[field])
        elif not _KIND_OK[kind](msg[field]):
            raise _bad(field, f"{str(msg[field])[:60]!r} is not a valid {kind.replace('_', ' ')}")
    if type_ == "hello":
        try:
            nonce = bytes.fromhex(msg["client_nonce"])
        except ValueError:
            nonce = b""
        if len(nonce) != NONCE_BYTES:
            raise _bad("client_nonce", f"need {2 * NONCE_BYTES} hex digits")
    return msg
