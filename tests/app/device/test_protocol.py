"""Protocol v1 conformance: every documented message round-trips and validates; malformed
frames are rejected with the documented code (offline codec and live emulator)."""

from __future__ import annotations

import functools
import hashlib
import hmac
import re
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from websockets.sync.client import connect

from app.device import messages as m
from app.device.emulator import DeviceEmulator
from app.device.errors import ErrorCode, ProtocolError
from app.device.protocol import (
    SUBPROTOCOL,
    TAG_BYTES,
    FrameCounter,
    Sender,
    derive_session_key,
    seal,
    tag,
    unseal,
)
from plant.types import ImpedanceParams
from tests.app.device.conftest import KEY
from tests.fakes import IDEAL, FakePlant

DOC = Path(__file__).resolve().parents[3] / "docs" / "device-protocol.md"
K = b"k" * 32


def _doc_examples() -> list[dict[str, Any]]:
    """Fresh copies of the JSON examples in docs/device-protocol.md."""
    return [orjson.loads(b) for b in _doc_blocks()]


@functools.cache
def _doc_blocks() -> tuple[str, ...]:
    return tuple(re.findall(r"```json\n(.*?)\n```", DOC.read_text(), flags=re.S))


def test_doc_has_an_example_of_every_message_and_every_code() -> None:
    text = DOC.read_text()
    assert {e["type"] for e in _doc_examples()} == set(m.MESSAGE_TYPES)
    for code in ErrorCode:
        assert f"| `{code.value}` |" in text, f"{code.value} undocumented"


@pytest.mark.parametrize("example", _doc_examples(), ids=lambda e: e["type"])
def test_every_documented_message_round_trips(example: dict[str, Any]) -> None:
    frame = seal(K, example)
    got = m.validate(unseal(K, frame))
    assert got == example
    assert frame[:TAG_BYTES] == tag(K, frame[TAG_BYTES:])


def _ok(type_: str) -> dict[str, Any]:
    return next(e for e in _doc_examples() if e["type"] == type_)


def _raw(payload: bytes) -> bytes:
    return tag(K, payload) + payload


def _with(type_: str, **change: Any) -> bytes:
    msg = {**_ok(type_), **change}
    return seal(K, {k: v for k, v in msg.items() if v is not _DROP})


_DROP = object()
_bad_cycle = {**_ok("cycle")}

MALFORMED: list[tuple[str, bytes, ErrorCode]] = [
    ("empty", b"", ErrorCode.MALFORMED),
    ("tag only", b"\x00" * TAG_BYTES, ErrorCode.MALFORMED),
    ("too large", b"\x00" * (2 << 20), ErrorCode.TOO_LARGE),
    ("bad tag", b"\x00" * TAG_BYTES + b'{"v":1}', ErrorCode.BAD_TAG),
    ("flipped byte", (lambda f: f[:-3] + b"X" + f[-2:])(seal(K, _ok("heartbeat"))),
     ErrorCode.BAD_TAG),
    ("not json", _raw(b"{v:1"), ErrorCode.MALFORMED),
    ("not utf-8", _raw(b"\xff\xfe"), ErrorCode.MALFORMED),
    ("array", _raw(b"[1,2]"), ErrorCode.MALFORMED),
    ("nan", _raw(b'{"v":1,"type":"heartbeat","n":1,"t_ms":NaN}'), ErrorCode.MALFORMED),
    ("version 2", _with("heartbeat", v=2), ErrorCode.BAD_VERSION),
    ("no version", _with("heartbeat", v=_DROP), ErrorCode.BAD_VERSION),
    ("unknown type", _with("heartbeat", type="reboot"), ErrorCode.UNKNOWN_TYPE),
    ("n zero", _with("heartbeat", n=0), ErrorCode.BAD_FIELD),
    ("n string", _with("heartbeat", n="3"), ErrorCode.BAD_FIELD),
    ("missing seq", _with("param_set", seq=_DROP), ErrorCode.BAD_FIELD),
    ("negative seq", _with("param_set", seq=-1), ErrorCode.BAD_FIELD),
    ("bool seq", _with("param_set", seq=True), ErrorCode.BAD_FIELD),
    ("missing phase", _with("param_set", params={"STF": IDEAL.to_mapping()["STF"]}),
     ErrorCode.BAD_FIELD),
    ("string K", _with("param_set", params={**IDEAL.to_mapping(),
     "SWE": {"k_nm_per_deg": "1", "theta_e_deg": 4.0, "c_nms_per_deg": 0.05}}),
     ErrorCode.BAD_FIELD),
    ("short array", _with("cycle", load_n=[1.0]), ErrorCode.BAD_FIELD),
    ("phase label 4", _with("cycle", phase=[0, 0, 1, 2, 3, 4]), ErrorCode.BAD_FIELD),
    ("time backwards", _with("cycle", t_s=[1.0, 0.9, 1.1, 1.2, 1.3, 1.4]), ErrorCode.BAD_FIELD),
    ("unknown flag", _with("cycle", flags=["tripped"]), ErrorCode.BAD_FIELD),
    ("bad state", _with("status", state="dancing"), ErrorCode.BAD_FIELD),
    ("inverted bounds", _with("welcome", bounds={**_ok("welcome")["bounds"],
     "STF": {"k_nm_per_deg": [5.0, 1.0], "theta_e_deg": [0, 1], "c_nms_per_deg": [0, 1]}}),
     ErrorCode.BAD_FIELD),
]  # fmt: skip


@pytest.mark.parametrize(("frame", "code"), [(f, c) for _, f, c in MALFORMED],
                         ids=[name for name, _, _ in MALFORMED])  # fmt: skip
def test_malformed_frames_are_rejected_with_the_documented_code(
    frame: bytes, code: ErrorCode
) -> None:
    with pytest.raises(ProtocolError) as err:
        m.validate(unseal(K, frame))
    assert err.value.code == code


def test_bad_field_errors_name_the_field() -> None:
    with pytest.raises(ProtocolError) as err:
        m.validate(unseal(K, _with("param_set", seq=_DROP)))
    assert err.value.field == "seq" and "seq" in str(err.value)


def test_frame_counter_rejects_duplicates_and_reordering_accepts_gaps() -> None:
    fc = FrameCounter()
    for n in (1, 2, 5):
        fc.check(n)
    assert fc.gaps == 2
    with pytest.raises(ProtocolError) as dup:
        fc.check(5)
    assert dup.value.code == ErrorCode.DUPLICATE
    with pytest.raises(ProtocolError) as ooo:
        fc.check(3)
    assert ooo.value.code == ErrorCode.OUT_OF_ORDER
    fc.check(6)


_num = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(_num, min_size=12, max_size=12), st.integers(1, 2**53))
def test_param_sets_round_trip_bit_exactly(values: list[float], seq: int) -> None:
    params = ImpedanceParams.from_array(np.array(values).reshape(4, 3))
    frame = Sender(K).frame("param_set", seq=seq, params=params.to_mapping())
    msg = m.validate(unseal(K, frame))
    assert msg["seq"] == seq and m.params_from_wire(msg["params"]) == params


def test_cycles_round_trip_exactly() -> None:
    c = FakePlant(seed=3).walk(1)[0]
    wire = orjson.loads(orjson.dumps(m.cycle_to_wire(c, 7, 3)))
    back = m.cycle_from_wire(m.validate({"v": 1, "type": "cycle", "n": 1, **wire}))
    assert back.index == 7 and back.flags == c.flags and back.phase.dtype == np.int8
    for f in ("t_s", "knee_angle_deg", "knee_velocity_deg_s", "load_n", "phase"):
        assert np.array_equal(getattr(back, f), getattr(c, f))


def test_session_key_depends_on_both_nonces() -> None:
    a = derive_session_key(b"pairkey1", b"\x00" * 16, b"\x01" * 16)
    assert a != derive_session_key(b"pairkey1", b"\x00" * 16, b"\x02" * 16)
    assert a != derive_session_key(b"pairkey2", b"\x00" * 16, b"\x01" * 16)
    assert a != derive_session_key(b"pairkey1", b"\x03" * 16, b"\x01" * 16)  # client nonce
    assert a != derive_session_key(b"pairkey1", b"\x01" * 16, b"\x00" * 16)  # their order
    # the derivation docs/device-protocol.md gives a device's firmware, computed from the text
    label = b"kneetune/device/v1"
    doc = hmac.new(b"pairkey1", label + b"\x00" * 16 + b"\x01" * 16, hashlib.sha256).digest()
    assert a == doc and len(a) == 32


def test_live_device_answers_bad_frames_with_error_codes(emulator: DeviceEmulator) -> None:
    key = KEY.encode()
    with connect(emulator.address, subprotocols=[SUBPROTOCOL], proxy=None) as ws:  # type: ignore[list-item]
        ws.send(Sender(key).frame("get_status"))
        err = unseal(key, ws.recv(timeout=2))  # type: ignore[arg-type]
        assert err["type"] == "error" and err["code"] == "NOT_READY"
    with connect(emulator.address, subprotocols=[SUBPROTOCOL], proxy=None) as ws:  # type: ignore[list-item]
        nonce = b"\x02" * 16
        ws.send(Sender(key).frame("hello", versions=[1], client_id="t", client_nonce=nonce.hex(),
                                  boot_id="", resume_from=0))  # fmt: skip
        w = unseal(key, ws.recv(timeout=2))  # type: ignore[arg-type]
        sk = derive_session_key(key, nonce, bytes.fromhex(w["device_nonce"]))
        tx = Sender(sk)
        tx.n = 1
        good = tx.frame("get_status")  # n=2
        cases = [
            (good, None),  # the first frame under K_s proves the key
            (good[:-2] + b"0}", "BAD_TAG"),
            (good, "DUPLICATE"),
            (tx.frame("param_set", seq=1), "BAD_FIELD"),  # n=3: counted, then refused
            (seal(sk, {"v": 1, "type": "get_status", "n": 1}), "OUT_OF_ORDER"),
            (tx.frame("welcome"), "UNKNOWN_TYPE"),
        ]
        for frame, code in cases:
            ws.send(frame)
            while True:
                msg = unseal(sk, ws.recv(timeout=2))  # type: ignore[arg-type]
                if msg["type"] in ("error", "status"):
                    break
            assert (msg.get("code") if msg["type"] == "error" else None) == code
    assert {c for c, _ in emulator.log.rejected} >= {
        "NOT_READY", "BAD_TAG", "BAD_FIELD", "DUPLICATE", "OUT_OF_ORDER", "UNKNOWN_TYPE"
    }  # fmt: skip


def test_device_emulator_command_is_registered() -> None:
    from server.cli import build_parser

    args = build_parser().parse_args(["device-emulator", "--port", "0", "--speed", "4"])
    assert args.command == "device-emulator" and args.port == 0 and args.speed == 4.0


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=6), inner,
                                                                 max_size=4),
    max_leaves=20,
)  # fmt: skip
_fields = sorted({f for fs in m.MESSAGE_TYPES.values() for f in fs})


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from(sorted(m.MESSAGE_TYPES)),
    st.dictionaries(st.sampled_from(_fields), _json, max_size=8),
    st.integers(0, 3),
)
def test_authentic_garbage_never_crashes_the_decoder(
    type_: str, fields: dict[str, Any], base: int
) -> None:
    """Any payload with a valid tag either validates or raises ProtocolError."""
    msg: dict[str, Any] = {**_ok(type_), **fields} if base else {"type": type_, **fields}
    msg.setdefault("v", 1)
    msg.setdefault("n", 1)
    try:
        payload = orjson.dumps(msg)
    except (TypeError, orjson.JSONEncodeError):
        return
    try:
        got = m.validate(unseal(K, _raw(payload)))
        if got["type"] == "param_set":
            m.params_from_wire(got["params"])
        elif got["type"] == "cycle":
            m.cycle_from_wire(got)
        elif got["type"] == "welcome":
            m.bounds_from_wire(got["bounds"])
    except ProtocolError:
        pass


def test_live_device_refuses_an_unsupported_version(emulator: DeviceEmulator) -> None:
    from websockets.exceptions import ConnectionClosed

    key = KEY.encode()
    with connect(emulator.address, subprotocols=[SUBPROTOCOL], proxy=None) as ws:  # type: ignore[list-item]
        ws.send(Sender(key).frame("hello", versions=[2], client_id="future",
                                  client_nonce="00" * 16, boot_id="", resume_from=0))  # fmt: skip
        err = unseal(key, ws.recv(timeout=2))  # type: ignore[arg-type]
        assert err["type"] == "error" and err["code"] == "BAD_VERSION"
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=2)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 4400
