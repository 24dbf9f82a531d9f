"""Device link addresses (docs/device-protocol.md section 1), checked before anything connects.

An address is `ws://` or `wss://`, a host, an optional port 1-65535 and an optional path. The
host is a DNS name (labels of letters, digits and inner hyphens, each 1-63 characters, 253
in all, the last one not all digits) or an IPv4 address in dotted-quad form. A name that
breaks these rules can never resolve (the resolver refuses it on every attempt), so it is
refused once, here, with what to change, instead of failing each reconnection.

DEVICE_ADDRESS states the whole rule as one pattern (the API schema publishes it, so that a
client can check an address before sending it); address_problem says which part is wrong.
"""

from __future__ import annotations

import ipaddress
import re
from typing import Final

MAX_HOST_CHARS: Final[int] = 253
"""Longest DNS name (characters, without a final dot), RFC 1035 section 2.3.4."""
MAX_LABEL_CHARS: Final[int] = 63
"""Longest DNS label (characters between dots), RFC 1035 section 2.3.4."""

_OCTET = r"(?:25[0-5]|2[0-4][0-9]|1[0-9][0-9]|[1-9]?[0-9])"
_LABEL = r"[A-Za-z0-9](?:[A-Za-z0-9\-]{0,61}[A-Za-z0-9])?"
_END = r"(?::|/|$)"
_IPV4 = rf"(?:{_OCTET}\.){{3}}{_OCTET}(?={_END})"
_NAME = rf"(?=[^:/]{{1,253}}\.?{_END})(?:{_LABEL}\.)*(?![0-9]+\.?{_END}){_LABEL}\.?"
_PORT = r"(?:6553[0-5]|655[0-2][0-9]|65[0-4][0-9]{2}|6[0-4][0-9]{3}|[1-5][0-9]{4}|[1-9][0-9]{0,3})"
DEVICE_ADDRESS: Final[str] = rf"^wss?://(?:{_IPV4}|{_NAME})(?::{_PORT})?(?:/[A-Za-z0-9._~\-/]*)?$"
"""Every address kneetune connects to, and only those (ECMAScript and Python syntax)."""
_SHAPE: Final = re.compile(r"wss?://([^:/]*)(?::([0-9]{1,5}))?(/[A-Za-z0-9._~\-/]*)?")
_FORM = "ws://<host>[:<port>][/<path>] or wss://..."


def _host_problem(host: str) -> str | None:
    name = host.removesuffix(".")
    if not name:
        return "the host is empty: name the device's host or IP address"
    if len(name) > MAX_HOST_CHARS:
        return (
            f"the host name is {len(name)} characters long (at most {MAX_HOST_CHARS}): "
            "use the device's IP address or a shorter name"
        )
    labels = name.split(".")
    for label in labels:
        if len(label) > MAX_LABEL_CHARS:
            return (
                f"the host label {label[:20]}... is {len(label)} characters long (at most "
                f"{MAX_LABEL_CHARS} between dots): use the device's IP address or its real name"
            )
        if not re.fullmatch(_LABEL, label):
            shown = repr(label) if label else "an empty label (two dots in a row)"
            return (
                f"the host {host[:80]!r} has {shown}: use letters, digits and inner hyphens, "
                "1 to 63 characters between dots"
            )
    if labels[-1].isdigit():  # an all-numeric top label names no DNS host: an IPv4 literal
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return f"{host} is not an IPv4 address: write four numbers 0-255, e.g. 192.168.1.20"
    return None


def address_problem(address: str) -> str | None:
    """What is wrong with a device address, in words that say what to change; None when it
    matches DEVICE_ADDRESS (whether a device answers there is only known by connecting)."""
    if re.fullmatch(DEVICE_ADDRESS, address):
        return None
    shape = _SHAPE.fullmatch(address)
    problem = None if shape is None else _host_problem(shape.group(1))
    port = None if shape is None else shape.group(2)
    if problem is None and port is not None and not 1 <= int(port) <= 65535:
        problem = f"port {port} is not a TCP port: use 1-65535 (the default is 8765)"
    return problem or (
        f"{address[:80]!r} is not a device address: use {_FORM} with a host name or an IPv4 address"
    )
