"""Device addresses: the published pattern (DEVICE_ADDRESS, in the API schema) and the
explaining check (address_problem) accept exactly the same addresses, and every accepted
host is one the resolver can encode, so a session never starts on an address that fails
each reconnection."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.device.address import DEVICE_ADDRESS, address_problem


@settings(max_examples=300, deadline=None)
@given(st.from_regex(DEVICE_ADDRESS, fullmatch=True))
def test_every_address_of_the_pattern_is_one_the_resolver_takes(address: str) -> None:
    assert address_problem(address) is None
    m = re.fullmatch(r"wss?://([^:/]*)(?::([0-9]+))?(/.*)?", address)
    assert m is not None
    host, port = m.group(1), m.group(2)
    host.encode("idna")  # what getaddrinfo does first: raises for a label over 63
    assert port is None or 1 <= int(port) <= 65535


LABELISH = st.text(alphabet="ak9-._:/[]", max_size=12)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["ws://", "wss://", "http://", "ws:/"]), LABELISH, LABELISH)
def test_the_check_and_the_pattern_agree(scheme: str, a: str, b: str) -> None:
    address = scheme + a + b
    problem = address_problem(address)
    assert (problem is None) == (re.fullmatch(DEVICE_ADDRESS, address) is not None)
    if problem is not None:
        assert re.search(r": (use|write|name) ", problem), problem  # says what to change


@pytest.mark.parametrize(
    ("address", "said"),
    [
        (f"ws://{'k' * 64}.local", "64 characters long (at most 63 between dots)"),
        ("ws://" + ".".join(["k" * 63] * 4), "255 characters long (at most 253)"),
        ("ws://knee..local", "an empty label"),
        ("ws://192.168.1.300", "not an IPv4 address"),
        ("ws://knee:70000", "port 70000 is not a TCP port"),
        ("file:///etc/passwd", "is not a device address"),
    ],
)
def test_each_refusal_says_what_to_change(address: str, said: str) -> None:
    problem = address_problem(address)
    assert problem is not None and said in problem
