"""Device link protocol v1: constants, error codes and authenticated frames.

A frame is one binary WebSocket message: a 16-byte tag followed by a UTF-8 JSON object.
The tag is the first 16 bytes of HMAC-SHA256(key, json_bytes); `hello` and `welcome` are
tagged with the pairing key itself, every later frame with the session key derived from the
pairing key and both nonces (derive_session_key). The JSON object always carries
`v` (protocol version), `type` and `n` (the sender's frame counter, 1, 2, 3, ... per
connection and direction). The full specification is docs/device-protocol.md.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
from collections import deque
from collections.abc import Awaitable, Callable
from typing import Any, Final

import orjson

from app.device.errors import ErrorCode, ProtocolError
from app.device.messages import MESSAGE_TYPES

PROTOCOL_VERSION: Final[int] = 1
SUBPROTOCOL: Final[str] = "kneetune.device.v1"
TAG_BYTES: Final[int] = 16
MAX_FRAME_BYTES: Final[int] = 1 << 20
NONCE_BYTES: Final[int] = 16

HANDSHAKE_TIMEOUT_S: Final[float] = 5.0
"""The device waits this long (s) for the hello, and again for the peer's proof of the key
(its first frame under the session key) after the welcome."""
HEARTBEAT_INTERVAL_S: Final[float] = 0.2
"""Each side sends a heartbeat when it has sent nothing else for this long (s)."""
HEARTBEAT_TIMEOUT_S: Final[float] = 1.0
"""A side that has received no valid frame for this long (s) declares the link lost."""
ACK_TIMEOUT_S: Final[float] = 0.25
"""The client resends an unacknowledged param_set after this long (s)."""
PARAM_ATTEMPTS: Final[int] = 4
"""Attempts (first send + 3 retries) before an unacknowledged param_set is surfaced."""
CYCLE_BUFFER: Final[int] = 256
"""Completed cycles the device keeps for `resend` after a gap or a reconnection."""
RESEND_MAX: Final[int] = 16
"""At most this many cycles answer one resend (or the replay after a reconnection), so that a
stop acknowledgment never queues behind megabytes of replayed cycles in the TCP stream."""
KDF_LABEL: Final[bytes] = b"kneetune/device/v1"


def new_nonce() -> bytes:
    """Fresh random nonce for the handshake (os-level CSPRNG)."""
    import secrets

    return secrets.token_bytes(NONCE_BYTES)


def pairing_key_bytes(pairing_key: str) -> bytes:
    """The pairing key as bytes (UTF-8 of the string shown on the device); must be >= 8."""
    if len(pairing_key) < 8:
        raise ValueError(
            "pairing_key is too short: use the key shown by the device (at least 8 characters)"
        )
    return pairing_key.encode("utf-8")


def derive_session_key(pairing_key: bytes, client_nonce: bytes, device_nonce: bytes) -> bytes:
    """HMAC-SHA256(pairing_key, KDF_LABEL || client_nonce || device_nonce)."""
    return hmac.new(pairing_key, KDF_LABEL + client_nonce + device_nonce, hashlib.sha256).digest()


def tag(key: bytes, payload: bytes) -> bytes:
    """First TAG_BYTES bytes of HMAC-SHA256(key, payload)."""
    return hmac.new(key, payload, hashlib.sha256).digest()[:TAG_BYTES]


def seal(key: bytes, message: dict[str, Any]) -> bytes:
    """Serialise a message (must already hold v, type, n) into a tagged frame."""
    payload = orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY)
    return tag(key, payload) + payload


def unseal(key: bytes, frame: bytes) -> dict[str, Any]:
    """Verify the tag and parse the JSON object; checks `v`, `type` and `n` only.

    Raises ProtocolError(TOO_LARGE | MALFORMED | BAD_TAG | BAD_VERSION | UNKNOWN_TYPE |
    BAD_FIELD). Field validation per type is messages.validate().
    """
    if len(frame) > MAX_FRAME_BYTES:
        raise ProtocolError(ErrorCode.TOO_LARGE, f"frame of {len(frame)} bytes")
    if len(frame) <= TAG_BYTES:
        raise ProtocolError(ErrorCode.MALFORMED, f"frame of {len(frame)} bytes has no payload")
    got, payload = frame[:TAG_BYTES], frame[TAG_BYTES:]
    if not hmac.compare_digest(got, tag(key, payload)):
        raise ProtocolError(ErrorCode.BAD_TAG, "HMAC tag mismatch (corrupt frame or wrong key)")
    return parse_payload(payload)


def parse_payload(payload: bytes) -> dict[str, Any]:
    """Parse and check the envelope of an already authenticated payload."""
    try:
        msg = orjson.loads(payload)
    except orjson.JSONDecodeError as e:
        raise ProtocolError(ErrorCode.MALFORMED, f"payload is not UTF-8 JSON: {e}") from None
    if not isinstance(msg, dict):
        raise ProtocolError(ErrorCode.MALFORMED, "payload must be a JSON object")
    if msg.get("v") != PROTOCOL_VERSION or isinstance(msg.get("v"), bool):
        raise ProtocolError(
            ErrorCode.BAD_VERSION, f"v={msg.get('v')!r}; this side speaks v={PROTOCOL_VERSION}", "v"
        )
    if msg.get("type") not in MESSAGE_TYPES:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f"type={msg.get('type')!r}", "type")
    n = msg.get("n")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"n={n!r}: need an integer >= 1", "n")
    return msg


class FrameCounter:
    """Receiver-side check of the sender's frame counter `n` on one connection.

    Counters must increase. A counter already seen (within the last `window`) is a
    DUPLICATE; a lower, unseen counter is OUT_OF_ORDER. Gaps (lost frames) are accepted
    and counted, since cycles and acknowledgments have their own recovery.
    """

    def __init__(self, window: int = 1024) -> None:
        self.highest = 0
        self.gaps = 0
        self._seen: deque[int] = deque(maxlen=window)
        self._seen_set: set[int] = set()

    def check(self, n: int) -> None:
        """Raise ProtocolError(DUPLICATE | OUT_OF_ORDER) or record n as received."""
        if n in self._seen_set:
            raise ProtocolError(ErrorCode.DUPLICATE, f"frame n={n} already received", "n")
        if n < self.highest:
            raise ProtocolError(ErrorCode.OUT_OF_ORDER, f"frame n={n} after n={self.highest}", "n")
        if n > self.highest + 1:
            self.gaps += n - self.highest - 1
        self.highest = n
        if len(self._seen) == self._seen.maxlen:
            self._seen_set.discard(self._seen[0])
        self._seen.append(n)
        self._seen_set.add(n)


class Sender:
    """Stamps v and the next frame counter onto outgoing messages of one connection."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.n = 0

    def frame(self, type_: str, **fields: Any) -> bytes:
        self.n += 1
        return seal(self.key, {"v": PROTOCOL_VERSION, "type": type_, "n": self.n, **fields})


class Outbox:
    """Ordered output of one connection: urgent messages (acks, stops) jump the queue.

    The frame counter is stamped when a message leaves the queue, so frames always go out
    with increasing `n` whatever their priority.
    """

    def __init__(self, sender: Sender, send: Callable[[bytes], Awaitable[None]]) -> None:
        self.sender = sender
        self._send = send
        self._queue: asyncio.PriorityQueue[tuple[int, int, str, dict[str, Any]]] = (
            asyncio.PriorityQueue()
        )
        self._order = 0
        self.sent: deque[tuple[int, str, dict[str, Any]]] = deque(maxlen=64)
        """(n, type, fields) of the last frames sent, so that an `error` (ref_n) names one."""

    def sent_as(self, n: int) -> tuple[str, dict[str, Any]] | None:
        """The type and fields of the recent frame sent with counter n, if any."""
        for m, type_, fields in self.sent:
            if m == n:
                return type_, fields
        return None

    def post(self, type_: str, fields: dict[str, Any], urgent: bool = False) -> None:
        """Queue a message (call on the connection's event loop)."""
        self._order += 1
        self._queue.put_nowait((0 if urgent else 1, self._order, type_, fields))

    async def run(self) -> None:
        """Send queued messages until cancelled or the connection fails."""
        while True:
            _, _, type_, fields = await self._queue.get()
            frame = self.sender.frame(type_, **fields)
            self.sent.append((self.sender.n, type_, fields))
            await self._send(frame)
