"""Device link protocol v1 error codes and the error a rejected frame raises.

The bottom of app/device: protocol (framing) and messages (schemas) both raise ProtocolError,
and neither imports the other for it. The codes are specified in docs/device-protocol.md.
"""

from __future__ import annotations

from enum import StrEnum

from plant.types import PlantError


class ErrorCode(StrEnum):
    """Machine-readable codes carried by `error` frames and refused `param_ack` frames."""

    MALFORMED = "MALFORMED"  # shorter than the tag, not UTF-8 JSON, or not a JSON object
    BAD_TAG = "BAD_TAG"  # HMAC tag does not match: corrupt frame or wrong key
    BAD_VERSION = "BAD_VERSION"  # `v` missing or not a supported protocol version
    UNKNOWN_TYPE = "UNKNOWN_TYPE"  # `type` missing or not a message of this version
    BAD_FIELD = "BAD_FIELD"  # a required field is missing, of the wrong type or invalid
    DUPLICATE = "DUPLICATE"  # frame counter `n` already received on this connection
    OUT_OF_ORDER = "OUT_OF_ORDER"  # `n` lower than the highest received, never seen
    TOO_LARGE = "TOO_LARGE"  # frame longer than 1 MiB (MAX_FRAME_BYTES)
    AUTH_FAILED = "AUTH_FAILED"  # hello tag wrong (pairing key mismatch)
    NOT_READY = "NOT_READY"  # a message other than hello before the handshake
    OUT_OF_BOUNDS = "OUT_OF_BOUNDS"  # param_set outside the declared bounds: not applied
    STALE_SEQ = "STALE_SEQ"  # param_set or reset_to_safe seq lower than the last answered one
    ESTOPPED = "ESTOPPED"  # emergency stop latched: send reset_to_safe to clear it
    INTERNAL = "INTERNAL"  # device-side failure; see the detail text


class ProtocolError(PlantError):
    """A frame or message was rejected; `code` is an ErrorCode, `field` the bad field.

    A PlantError: the device link is a plant, and what it cannot read is a plant's error."""

    def __init__(self, code: ErrorCode, detail: str, field: str | None = None) -> None:
        super().__init__(f"{code.value}: {detail}")
        self.code = code
        self.detail = detail
        self.field = field
