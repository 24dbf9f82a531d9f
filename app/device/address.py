"""Device link addresses (docs/device-protocol.md section 1), checked before anything connects.

An address is `ws://` or `wss://`, a host, an optional port and an optional path. The host is
a DNS name (labels of letters, digits and inner hyphens, each 1-63 characters, 253 in all),
an IPv4 address in dotted-quad form, or an IPv6 address in brackets. A name that breaks
these rules can never resolve (the resolver refuses it on every attempt), so it is refused
once, here, with what to change, instead of failing each reconnection.
"""

from __future__ import annotations

import ipaddress
import re
from typing import Final

DEVICE_ADDRESS: Final[str] = (
    r"^wss?://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+)(:[0-9]{1,5})?(/[A-Za-z0-9._~\-/]*)?$"
)
"""The shape of an address; address_problem checks the host and port inside it."""
MAX_HOST_CHARS: Final[int] = 253
"""Longest DNS name (characters, without a final dot), RFC 1035 section 2.3.4."""
MAX_LABEL_CHARS: Final[int] = 63
"""Longest DNS label (characters between dots), RFC 1035 section 2.3.4."""
_LABEL: Final = re.compile(r"[A-Za-z0-9]([A-Za-z0-9\-]*[A-Za-z0-9])?")
_FORM = "ws://<host>[:<port>][/<path>] or wss://..."


def _host_problem(host: str) -> str | None:
    if host.startswith("["):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            return f"{host} is not an IPv6 address: write it as [<IPv6 address>]"
        return None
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
        if not _LABEL.fullmatch(label):
            shown = repr(label) if label else "an empty label (two dots in a row)"
            return (
                f"the host {host!r} has {shown}: a label is letters, digits and inner "
                "hyphens, 1 to 63 characters"
            )
    if labels[-1].isdigit():  # an all-numeric top label names no DNS host: an IPv4 literal
        try:
            ipaddress.IPv4Address(name)
        except ValueError:
            return f"{host} is not an IPv4 address: write four numbers 0-255, e.g. 192.168.1.20"
    return None


def address_problem(address: str) -> str | None:
    """What is wrong with a device address, in words that say what to change; None when it is
    well formed (whether a device answers there is only known by connecting)."""
    m = re.fullmatch(DEVICE_ADDRESS, address)
    if m is None:
        return (
            f"{address[:80]!r} is not a device address: use {_FORM} with a host name, an "
            "IPv4 address or a bracketed IPv6 address"
        )
    host, port = m.group(1), m.group(2)
    problem = _host_problem(host)
    if problem is None and port is not None and not 1 <= int(port[1:]) <= 65535:
        problem = f"port {port[1:]} is not a TCP port: use 1-65535 (the default is 8765)"
    return problem
