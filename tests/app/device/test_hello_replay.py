"""Device link hardening: a replayed hello changes nothing and displaces nobody until the peer
proves the key; frames above 1 MiB close with 1009; the documented key-derivation vectors
and conventions hold for the reference implementation."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from app.device.emulator import DeviceEmulator
from app.device.plant import DeviceLinkPlant
from app.device.protocol import (
    MAX_FRAME_BYTES,
    SUBPROTOCOL,
    Sender,
    derive_session_key,
    tag,
    unseal,
)
from tests.app.device.conftest import KEY
from tests.waiting import wait_for

DOC = Path(__file__).resolve().parents[3] / "docs" / "device-protocol.md"


def _raw(emulator: DeviceEmulator) -> ClientConnection:
    return connect(emulator.address, subprotocols=[SUBPROTOCOL], proxy=None)  # type: ignore[list-item]


def _hello(nonce: bytes) -> bytes:
    return Sender(KEY.encode()).frame(
        "hello", versions=[1], client_id="t", client_nonce=nonce.hex(), boot_id="", resume_from=0
    )


def _close_code(ws: ClientConnection) -> int | None:
    with pytest.raises(ConnectionClosed) as closed:
        for _ in range(10_000):
            ws.recv(timeout=7)
    return closed.value.rcvd.code if closed.value.rcvd is not None else None


def _wait(pred: Any, timeout_s: float = 10.0) -> None:
    wait_for(pred, timeout_s, what="the condition")


def test_a_replayed_hello_changes_nothing_on_a_stopped_knee(emulator: DeviceEmulator) -> None:
    """Captured hello bytes, resent from another socket: a welcome comes back (the device
    cannot tell), but the knee stays stopped and the attacker is closed with 4401."""
    captured = _hello(b"\x07" * 16)
    with _raw(emulator) as real:  # the real client's connection, then a stop
        real.send(captured)
        w = unseal(KEY.encode(), real.recv(timeout=2))  # type: ignore[arg-type]
        ks = derive_session_key(KEY.encode(), b"\x07" * 16, bytes.fromhex(w["device_nonce"]))
        real.send(Sender(ks).frame("stop", emergency=False, reason="end of session"))
        _wait(lambda: emulator.walker.snapshot()["state"] == "stopped")
    _wait(lambda: emulator._active is None)
    with _raw(emulator) as attacker:
        attacker.send(captured)  # the same bytes again
        w = unseal(KEY.encode(), attacker.recv(timeout=2))  # type: ignore[arg-type]
        assert w["type"] == "welcome"
        assert emulator.walker.snapshot()["state"] == "stopped"  # unchanged by the hello
        attacker.send(captured)  # cannot derive K_s: anything it sends fails the proof
        assert _close_code(attacker) == 4401
    assert emulator.walker.snapshot()["state"] == "stopped"
    assert "AUTH_FAILED" in {c for c, _ in emulator.log.rejected}


def test_a_replayed_hello_does_not_displace_the_controlling_client(
    emulator: DeviceEmulator,
) -> None:
    from tests.fakes import IDEAL

    plant = DeviceLinkPlant(emulator.address, KEY)
    try:
        plant.apply(IDEAL)
        plant.walk(1)  # connected, handshake complete, walking
        conn = emulator._active
        assert conn is not None and emulator.log.connections == 1
        with _raw(emulator) as attacker:
            attacker.send(_hello(b"\x09" * 16))
            assert unseal(KEY.encode(), attacker.recv(timeout=2))["type"] == "welcome"  # type: ignore[arg-type]
            assert emulator._active is conn  # not displaced by the hello
            assert _close_code(attacker) == 4401  # silent: no proof within 5 s
        assert emulator._active is conn and emulator.log.connections == 1
        assert plant.is_linked() and len(plant.walk(2)) == 2  # the real client never noticed
    finally:
        plant.stop()


def test_a_client_that_proves_the_key_does_replace_the_old_connection(
    emulator: DeviceEmulator,
) -> None:
    first = DeviceLinkPlant(emulator.address, KEY)
    try:
        _wait(lambda: emulator._active is not None)
        old = emulator._active
        with _raw(emulator) as ws:
            ws.send(_hello(b"\x0a" * 16))
            w = unseal(KEY.encode(), ws.recv(timeout=2))  # type: ignore[arg-type]
            ks = derive_session_key(KEY.encode(), b"\x0a" * 16, bytes.fromhex(w["device_nonce"]))
            ws.send(Sender(ks).frame("get_status"))  # the proof
            _wait(lambda: emulator._active is not old and emulator._active is not None)
            assert emulator.log.connections == 2
    finally:
        first.stop()


def test_a_frame_above_1_mib_closes_with_1009(emulator: DeviceEmulator) -> None:
    with _raw(emulator) as ws:
        ws.send(b"\x00" * (MAX_FRAME_BYTES + 1))
        assert _close_code(ws) == 1009


def _vectors() -> list[dict[str, str]]:
    blocks = re.findall(r"```kdf\n(.*?)\n```", DOC.read_text(), flags=re.S)
    out = []
    for b in blocks:
        pairs = (line.split("=", 1) for line in b.splitlines() if "=" in line)
        out.append({k.strip(): v.strip() for k, v in pairs})
    return out


def test_the_documented_key_derivation_vectors_hold() -> None:
    vectors = _vectors()
    assert len(vectors) == 2
    for v in vectors:
        kp = bytes.fromhex(v["K_pair"])
        ks = derive_session_key(
            kp, bytes.fromhex(v["client_nonce"]), bytes.fromhex(v["device_nonce"])
        )
        assert ks.hex() == v["K_s"]
        if "payload" in v:
            payload = v["payload"].encode()
            assert tag(kp, payload).hex() == v["tag(K_pair)"]
            assert tag(ks, payload).hex() == v["tag(K_s)"]
    assert bytes.fromhex(vectors[0]["K_pair"]) == KEY.encode()
    assert bytes.fromhex(vectors[1]["K_pair"]) == "clé-du-genou-42".encode()


def test_frame_counters_restart_under_the_session_key_as_documented(
    emulator: DeviceEmulator,
) -> None:
    with _raw(emulator) as ws:
        ws.send(_hello(b"\x05" * 16))
        w = unseal(KEY.encode(), ws.recv(timeout=2))  # type: ignore[arg-type]
        assert w["n"] == 1
        ks = derive_session_key(KEY.encode(), b"\x05" * 16, bytes.fromhex(w["device_nonce"]))
        ws.send(Sender(ks).frame("get_status"))  # n = 1 again, under K_s
        first = unseal(ks, ws.recv(timeout=2))  # type: ignore[arg-type]
        assert first["n"] == 1 and first["type"] in ("status", "heartbeat", "cycle")


def test_the_documented_conventions_hold_for_the_sim_walker() -> None:
    """Knee angle 0 = extended, flexion positive; velocity = d(angle)/dt; load >= 0, about
    0 in swing and near body weight in stance; t_s strictly increasing."""
    from sim.patients import PRESETS
    from sim.plant import SimPlant

    plant = SimPlant(PRESETS["default"], seed=0)
    try:
        c = plant.walk(3)[-1]
    finally:
        plant.stop()
    assert np.all(np.diff(c.t_s) > 0)
    assert c.knee_angle_deg.max() > 45 and c.knee_angle_deg.min() > -10  # swing flexion +
    slope = np.gradient(c.knee_angle_deg, c.t_s)
    assert np.corrcoef(slope, c.knee_velocity_deg_s)[0, 1] > 0.9  # same sign and frame
    swing = np.isin(c.phase, (2, 3))
    assert np.all(c.load_n >= 0)
    assert np.median(c.load_n[swing]) < 0.05 * c.body_weight_n
    assert c.load_n[~swing].max() > 0.5 * c.body_weight_n
