"""osl_agent.wire and osl_agent.everyday against the protocol's shared test vectors
(docs/device-protocol-vectors.json at the repository's root).

kneetune's own tests read the same file (tests/app/device/test_vectors.py), so the agent's
vendored framing, frame counter, message checks and everyday file are held to one set of
bytes, not to kneetune's code (which the agent never imports)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from osl_agent import wire as w
from osl_agent.everyday import Everyday
from osl_agent.params import Bounds, Params

VECTORS: dict[str, Any] = json.loads(
    (Path(__file__).resolve().parents[3] / "docs" / "device-protocol-vectors.json").read_text(
        encoding="utf-8"
    )
)
K = VECTORS["keys"]


def key(name: str) -> bytes:
    return {"pairing": K["pairing_key"].encode(), "session": bytes.fromhex(K["session_key"])}[name]


def names(cases: list[dict[str, Any]]) -> list[str]:
    return [case["name"] for case in cases]


def test_constants_and_the_session_key() -> None:
    c = VECTORS["constants"]
    assert (w.PROTOCOL_VERSION, w.SUBPROTOCOL, w.TAG_BYTES, w.NONCE_BYTES) == (
        c["protocol_version"], c["subprotocol"], c["tag_bytes"], c["nonce_bytes"],
    )  # fmt: skip
    assert (w.MAX_FRAME_BYTES, w.KDF_LABEL) == (c["max_frame_bytes"], c["kdf_label"].encode())
    got = w.derive_session_key(
        w.pairing_key_bytes(K["pairing_key"]),
        bytes.fromhex(K["client_nonce"]),
        bytes.fromhex(K["device_nonce"]),
    )
    assert got.hex() == K["session_key"]


@pytest.mark.parametrize("case", VECTORS["kdf"], ids=names(VECTORS["kdf"]))
def test_session_keys_and_tags_follow_the_vector(case: dict[str, Any]) -> None:
    pairing = w.pairing_key_bytes(case["pairing_key"])
    session = w.derive_session_key(
        pairing, bytes.fromhex(case["client_nonce"]), bytes.fromhex(case["device_nonce"])
    )
    assert session.hex() == case["session_key"]
    if "payload" in case:
        payload = case["payload"].encode()
        assert w.tag(pairing, payload).hex() == case["tag_pairing"]
        assert w.tag(session, payload).hex() == case["tag_session"]


@pytest.mark.parametrize("case", VECTORS["sealed"], ids=names(VECTORS["sealed"]))
def test_seal_gives_the_vector_bytes_and_unseal_reads_them(case: dict[str, Any]) -> None:
    frame = bytes.fromhex(case["frame"])
    assert w.seal(key(case["key"]), case["message"]) == frame
    assert w.unseal(key(case["key"]), frame) == case["message"]


@pytest.mark.parametrize("case", VECTORS["accepted"], ids=names(VECTORS["accepted"]))
def test_unseal_accepts_another_senders_layout(case: dict[str, Any]) -> None:
    assert w.unseal(key(case["key"]), bytes.fromhex(case["frame"])) == case["message"]


@pytest.mark.parametrize("case", VECTORS["rejected"], ids=names(VECTORS["rejected"]))
def test_unseal_refuses_with_the_vector_code(case: dict[str, Any]) -> None:
    with pytest.raises(w.ProtocolError) as err:
        w.unseal(key(case["key"]), bytes.fromhex(case["frame"]))
    assert err.value.code == case["code"]


def test_a_frame_one_byte_over_the_limit_is_too_large() -> None:
    with pytest.raises(w.ProtocolError) as err:
        w.unseal(key("session"), bytes(VECTORS["constants"]["max_frame_bytes"] + 1))
    assert err.value.code == "TOO_LARGE"


@pytest.mark.parametrize("case", VECTORS["counters"], ids=names(VECTORS["counters"]))
def test_frame_counter_follows_the_vector(case: dict[str, Any]) -> None:
    counter = w.FrameCounter()
    codes: list[str | None] = []
    for n in case["n"]:
        try:
            counter.check(n)
        except w.ProtocolError as e:
            codes.append(e.code)
        else:
            codes.append(None)
    assert (codes, counter.gaps) == (case["codes"], case["gaps"])


@pytest.mark.parametrize("case", VECTORS["client_messages"], ids=names(VECTORS["client_messages"]))
def test_device_bound_message_checks_follow_the_vector(case: dict[str, Any]) -> None:
    if case["code"] is None:
        assert w.validate_client(case["message"]) == case["message"]
        return
    with pytest.raises(w.ProtocolError) as err:
        w.validate_client(case["message"])
    assert err.value.code == case["code"]


@pytest.mark.parametrize(
    "case", VECTORS["everyday"]["files"], ids=names(VECTORS["everyday"]["files"])
)
def test_everyday_file_loads_as_the_vector_says(case: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "everyday.json"
    path.write_text(case["text"], encoding="utf-8")
    held = Everyday(path, Bounds.from_wire(VECTORS["everyday"]["bounds"])).load()
    assert (None if held is None else held.to_wire()) == case["loads"]


def test_a_stored_everyday_set_is_a_file_every_implementation_loads(tmp_path: Path) -> None:
    """store() writes the keys of the vector file; its first case's set reads back equal."""
    path = tmp_path / "everyday.json"
    params = VECTORS["everyday"]["files"][0]["loads"]
    stored = Everyday(path, Bounds.from_wire(VECTORS["everyday"]["bounds"])).store(
        Params.from_wire(params)
    )
    written = json.loads(path.read_text(encoding="utf-8"))
    assert sorted(written) == VECTORS["everyday"]["stored_keys"]
    assert written["params"] == params == stored.to_wire()
