"""app/device against the protocol's shared test vectors (docs/device-protocol-vectors.json).

The OSL agent's tests read the same file (agents/osl/tests/test_vectors.py), so the two
implementations of the framing, the frame counter, the message checks and the everyday file
are held to one set of bytes, not to each other's code."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from app.device import protocol as p
from app.device.errors import ProtocolError
from app.device.everyday import EverydayFile
from app.device.messages import CLIENT_TYPES, bounds_from_wire, validate
from plant.types import ImpedanceParams

DOCS = Path(__file__).resolve().parents[3] / "docs"
DOC = DOCS / "device-protocol.md"
VECTORS: dict[str, Any] = json.loads(
    (DOCS / "device-protocol-vectors.json").read_text(encoding="utf-8")
)
K = VECTORS["keys"]


def key(name: str) -> bytes:
    return {"pairing": K["pairing_key"].encode(), "session": bytes.fromhex(K["session_key"])}[name]


def names(section: str) -> list[str]:
    return [case["name"] for case in VECTORS[section]]


def test_constants_and_the_session_key() -> None:
    c = VECTORS["constants"]
    assert (p.PROTOCOL_VERSION, p.SUBPROTOCOL, p.TAG_BYTES, p.NONCE_BYTES) == (
        c["protocol_version"], c["subprotocol"], c["tag_bytes"], c["nonce_bytes"],
    )  # fmt: skip
    assert (p.MAX_FRAME_BYTES, p.KDF_LABEL) == (c["max_frame_bytes"], c["kdf_label"].encode())
    got = p.derive_session_key(
        p.pairing_key_bytes(K["pairing_key"]),
        bytes.fromhex(K["client_nonce"]),
        bytes.fromhex(K["device_nonce"]),
    )
    assert got.hex() == K["session_key"]


@pytest.mark.parametrize("case", VECTORS["kdf"], ids=names("kdf"))
def test_session_keys_and_tags_follow_the_vector(case: dict[str, Any]) -> None:
    pairing = p.pairing_key_bytes(case["pairing_key"])
    session = p.derive_session_key(
        pairing, bytes.fromhex(case["client_nonce"]), bytes.fromhex(case["device_nonce"])
    )
    assert session.hex() == case["session_key"]
    if "payload" in case:
        payload = case["payload"].encode()
        assert p.tag(pairing, payload).hex() == case["tag_pairing"]
        assert p.tag(session, payload).hex() == case["tag_session"]


@pytest.mark.parametrize("case", VECTORS["sealed"], ids=names("sealed"))
def test_seal_gives_the_vector_bytes_and_unseal_reads_them(case: dict[str, Any]) -> None:
    frame = bytes.fromhex(case["frame"])
    assert p.seal(key(case["key"]), case["message"]) == frame
    assert p.unseal(key(case["key"]), frame) == case["message"]


@pytest.mark.parametrize("case", VECTORS["accepted"], ids=names("accepted"))
def test_unseal_accepts_another_senders_layout(case: dict[str, Any]) -> None:
    assert p.unseal(key(case["key"]), bytes.fromhex(case["frame"])) == case["message"]


@pytest.mark.parametrize("case", VECTORS["rejected"], ids=names("rejected"))
def test_unseal_refuses_with_the_vector_code(case: dict[str, Any]) -> None:
    with pytest.raises(ProtocolError) as err:
        p.unseal(key(case["key"]), bytes.fromhex(case["frame"]))
    assert err.value.code == case["code"]


def test_a_frame_one_byte_over_the_limit_is_too_large() -> None:
    with pytest.raises(ProtocolError) as err:
        p.unseal(key("session"), bytes(VECTORS["constants"]["max_frame_bytes"] + 1))
    assert err.value.code == "TOO_LARGE"


@pytest.mark.parametrize("case", VECTORS["counters"], ids=names("counters"))
def test_frame_counter_follows_the_vector(case: dict[str, Any]) -> None:
    counter = p.FrameCounter()
    codes: list[str | None] = []
    for n in case["n"]:
        try:
            counter.check(n)
        except ProtocolError as e:
            codes.append(e.code)
        else:
            codes.append(None)
    assert (codes, counter.gaps) == (case["codes"], case["gaps"])


@pytest.mark.parametrize("case", VECTORS["client_messages"], ids=names("client_messages"))
def test_device_bound_message_checks_follow_the_vector(case: dict[str, Any]) -> None:
    if case["code"] is None:
        assert validate(case["message"], CLIENT_TYPES) == case["message"]
        return
    with pytest.raises(ProtocolError) as err:
        validate(case["message"], CLIENT_TYPES)
    assert err.value.code == case["code"]


@pytest.mark.parametrize(
    "case", VECTORS["everyday"]["files"], ids=[c["name"] for c in VECTORS["everyday"]["files"]]
)
def test_everyday_file_loads_as_the_vector_says(case: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "everyday.json"
    path.write_text(case["text"], encoding="utf-8")
    held = EverydayFile(path, bounds_from_wire(VECTORS["everyday"]["bounds"])).load()
    assert (None if held is None else held.to_mapping()) == case["loads"]


def test_the_key_derivation_blocks_of_the_protocol_doc_are_vectors_here() -> None:
    """docs/device-protocol.md shows two of the kdf cases as text: they stay equal."""
    blocks = re.findall(r"```kdf\n(.*?)\n```", DOC.read_text(encoding="utf-8"), flags=re.S)
    shown = []
    for b in blocks:
        pairs = (line.split("=", 1) for line in b.splitlines() if "=" in line)
        v = {k.strip(): x.strip() for k, x in pairs}
        shown.append((v["K_pair"], v["client_nonce"], v["device_nonce"], v["K_s"]))
    cases = {
        (c["pairing_key"].encode().hex(), c["client_nonce"], c["device_nonce"], c["session_key"])
        for c in VECTORS["kdf"]
    }
    assert len(shown) == 2 and set(shown) <= cases


def test_a_stored_everyday_set_is_a_file_every_implementation_loads(tmp_path: Path) -> None:
    """store() writes the keys of the vector file; its first case's set reads back equal."""
    path = tmp_path / "everyday.json"
    params = VECTORS["everyday"]["files"][0]["loads"]
    stored = EverydayFile(path, bounds_from_wire(VECTORS["everyday"]["bounds"])).store(
        ImpedanceParams.from_mapping(params)
    )
    written = json.loads(path.read_text(encoding="utf-8"))
    assert sorted(written) == VECTORS["everyday"]["stored_keys"]
    assert written["params"] == params == stored.to_mapping()
