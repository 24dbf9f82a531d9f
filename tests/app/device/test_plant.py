"""DeviceLinkPlant against the emulator: the Plant contract, refusals, estop, link loss."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

import pytest
from websockets.sync.client import connect

from app.device.emulator import DeviceEmulator
from app.device.link import Link
from app.device.plant import DeviceAddressError, DeviceAuthError, DeviceLinkPlant
from app.device.protocol import SUBPROTOCOL, Sender, derive_session_key, unseal
from app.device.proxy import FaultProxy
from plant.conformance import check_plant
from plant.types import (
    EmergencyStopLatchedError,
    LinkLostError,
    OutOfBoundsError,
    PhaseParams,
    PlantFaultError,
)
from tests.app.device.conftest import CYCLE_DELAY_S, KEY
from tests.fakes import BOUNDS, IDEAL, FakePlant
from tests.waiting import wait_for


def test_device_link_plant_conforms(emulator: DeviceEmulator) -> None:
    check_plant(lambda: DeviceLinkPlant(emulator.address, KEY))
    assert all(BOUNDS.violations(p) == [] for p in emulator.walker.plant.applied)  # type: ignore[attr-defined]


def test_wrong_key_and_missing_device_are_typed_errors(emulator: DeviceEmulator) -> None:
    with pytest.raises(DeviceAuthError, match="pairing key"):
        DeviceLinkPlant(emulator.address, "not-the-key", timeout_s=2)
    assert emulator.log.rejected[-1][0] == "AUTH_FAILED"
    with pytest.raises(DeviceAuthError, match="pairing_key"):
        DeviceLinkPlant(emulator.address, "short")
    with pytest.raises(LinkLostError, match="no device answered"):
        DeviceLinkPlant("ws://127.0.0.1:9", KEY, timeout_s=0.5)


BAD_HOST = f"ws://{'k' * 64}.local:8765"  # a DNS label of 64 characters: no resolver takes it


@pytest.mark.parametrize("address", [BAD_HOST, "ws://127.0.0.1:99999"])
def test_an_address_that_can_never_connect_is_a_typed_error_at_once(address: str) -> None:
    with pytest.raises(DeviceAddressError, match=r"correct the session's plant\.address"):
        DeviceLinkPlant(address, KEY, timeout_s=60)  # returns at the first attempt


def test_a_host_the_resolver_refuses_fails_once_without_a_traceback(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The link itself (past the address check) gives up on a host name the resolver refuses
    on its first attempt, with one warning that names the field, and never reconnects."""
    link = Link(BAD_HOST, KEY, client_id="kneetune-test")

    async def other_tasks() -> int:
        return len(asyncio.all_tasks()) - 1

    with caplog.at_level(logging.DEBUG, logger="app.device.link"):
        link.start()
        try:
            assert not link.wait_linked(30)
            assert link.address_error is not None and "plant.address" in link.address_error
            wait_for(lambda: link._lt.run(other_tasks()) == 0, 10, what="the loop to end")
        finally:
            link.close()
    records = [r for r in caplog.records if r.name == "app.device.link"]
    assert [(r.levelno, r.exc_info) for r in records] == [(logging.WARNING, None)]
    assert "idna" in records[0].getMessage()


def test_describe_carries_the_device_declaration(emulator: DeviceEmulator) -> None:
    p = DeviceLinkPlant(emulator.address, KEY)
    d = p.describe()
    assert d.kind == "device" and d.bounds == BOUNDS and d.sample_rate_hz == 200.0
    assert d.units["k_nm_per_deg"] == "Nm/deg" and "resend" in d.capabilities
    p.stop()


def _raw_session(address: str) -> tuple[object, Sender, bytes]:
    ws = connect(address, subprotocols=[SUBPROTOCOL], proxy=None)  # type: ignore[list-item]
    nonce = b"\x01" * 16
    ws.send(
        Sender(KEY.encode()).frame(
            "hello", versions=[1], client_id="raw", client_nonce=nonce.hex(), boot_id="",
            resume_from=0,
        )
    )  # fmt: skip
    welcome = unseal(KEY.encode(), ws.recv())
    key = derive_session_key(KEY.encode(), nonce, bytes.fromhex(welcome["device_nonce"]))
    return ws, Sender(key), key


def _recv_type(ws: object, key: bytes, type_: str) -> dict[str, object]:
    while True:
        msg = unseal(key, ws.recv(timeout=2))  # type: ignore[attr-defined]
        if msg["type"] == type_:
            return msg


def test_device_refuses_out_of_bounds_even_from_a_rogue_client(emulator: DeviceEmulator) -> None:
    ws, tx, key = _raw_session(emulator.address)
    bad = IDEAL.replace_phase("SWF", PhaseParams(5.0, 50.0, 0.01)).to_mapping()
    ws.send(tx.frame("param_set", seq=1, params=bad))  # type: ignore[attr-defined]
    ack = _recv_type(ws, key, "param_ack")
    assert ack["accepted"] is False and ack["code"] == "OUT_OF_BOUNDS"
    assert "SWF.k_nm_per_deg=5" in str(ack["detail"])
    ws.send(tx.frame("param_set", seq=2, params=IDEAL.to_mapping()))  # type: ignore[attr-defined]
    assert _recv_type(ws, key, "param_ack")["accepted"] is True
    # a retry of seq 2 (new frame, same seq) is re-acknowledged, an older seq is stale
    ws.send(tx.frame("param_set", seq=2, params=IDEAL.to_mapping()))  # type: ignore[attr-defined]
    again = _recv_type(ws, key, "param_ack")
    assert again["accepted"] is True and again["duplicate"] is True
    ws.send(tx.frame("param_set", seq=1, params=IDEAL.to_mapping()))  # type: ignore[attr-defined]
    assert _recv_type(ws, key, "param_ack")["code"] == "STALE_SEQ"
    ws.close()  # type: ignore[attr-defined]
    plant = emulator.walker.plant
    assert isinstance(plant, FakePlant)
    # the accepted set reaches the knee at the next cycle; the refused one never does
    wait_for(lambda: IDEAL in plant.applied, 10, what="the accepted set applied to the knee")
    assert all(BOUNDS.violations(p) == [] for p in plant.applied)
    assert [s for s, _, _ in emulator.log.refused] == [1, 1]


def test_client_refuses_before_sending(proxy: FaultProxy) -> None:
    p = DeviceLinkPlant(proxy.address, KEY)
    with pytest.raises(OutOfBoundsError, match=r"STF\.theta_e_deg"):
        p.apply(IDEAL.replace_phase("STF", PhaseParams(3.0, 40.0, 0.06)))
    p.apply(IDEAL)
    p.stop()
    assert {m["seq"] for m in proxy.log.param_sets} == {1}  # only the valid set (or retries)
    assert all(BOUNDS.violations(_p(m)) == [] for m in proxy.log.param_sets)


def _p(msg: dict[str, object]):  # type: ignore[no-untyped-def]
    from plant.types import ImpedanceParams

    return ImpedanceParams.from_mapping(msg["params"])  # type: ignore[arg-type]


def test_emergency_stop_latches_until_the_explicit_release(emulator: DeviceEmulator) -> None:
    p = DeviceLinkPlant(emulator.address, KEY)
    p.apply(IDEAL)
    assert len(p.walk(1)) == 1
    assert p.emergency_stop() is True and p.is_latched()
    assert p.last_estop_latency_s is not None and p.last_estop_latency_s > 0
    assert emulator.walker.snapshot()["state"] == "estopped"
    with pytest.raises(EmergencyStopLatchedError, match="release_emergency_stop"):
        p.apply(IDEAL.replace_phase("STE", PhaseParams(4.5, 7.0, 0.06)))
    with pytest.raises(EmergencyStopLatchedError, match="emergency-stopped"):
        p.walk(1)
    n_rx = len(emulator.log.received)
    p.reset_to_safe()  # never clears a latch: nothing is sent
    # a second (idempotent) latched stop, acknowledged: the link is ordered, so anything
    # reset_to_safe had sent would have reached the device before it
    assert p.emergency_stop() is True
    assert emulator.walker.snapshot()["state"] == "estopped"
    assert [t for t, _ in emulator.log.received[n_rx:] if t not in ("resend", "heartbeat")] == [
        "stop"
    ]
    p.release_emergency_stop()
    assert emulator.log.received[-1][0] == "reset_to_safe" and not p.is_latched()
    assert emulator.walker.snapshot()["state"] == "walking"
    assert len(p.walk(2)) == 2
    p.stop()
    p.stop()
    assert emulator.walker.snapshot()["state"] == "stopped"


class _StaleStatusEmulator(DeviceEmulator):
    """A device that had a status queued when each frame arrived: the urgent answer (stop_ack,
    param_ack) overtakes it, so the status describing the knee before the frame comes after."""

    def _receive(self, conn, frame):  # type: ignore[no-untyped-def]
        conn.post("status", self.walker.snapshot())
        super()._receive(conn, frame)


def test_a_status_older_than_the_ack_does_not_undo_a_latch_transition() -> None:
    emu = _StaleStatusEmulator(FakePlant(seed=1, delay_s=CYCLE_DELAY_S), KEY).start()
    try:
        p = DeviceLinkPlant(emu.address, KEY)
        p.apply(IDEAL)
        assert "stale_snapshots" not in p.link.stats_snapshot()
        assert p.emergency_stop() is True
        wait_for(lambda: p.link.stats_snapshot().get("stale_snapshots", 0) >= 1, 5.0,
                 what="the pre-stop status (latched false) arrived after the stop_ack")  # fmt: skip
        assert p.is_latched()  # the older snapshot did not unlatch the client's view
        stale = p.link.stats_snapshot()["stale_snapshots"]
        p.release_emergency_stop()
        wait_for(lambda: p.link.stats_snapshot()["stale_snapshots"] > stale, 5.0,
                 what="the pre-release status (latched) came after the param_ack")  # fmt: skip
        assert not p.is_latched() and not emu.walker.snapshot()["latched"]
        p.stop()  # the plain stop that ends a released session is sent, not skipped
        assert emu.log.received[-1] == ("stop", {"emergency": False, "reason": "session end"})
        assert emu.walker.snapshot()["state"] == "stopped"
    finally:
        emu.close()


def test_heartbeat_loss_raises_link_lost_and_the_link_heals(proxy: FaultProxy) -> None:
    p = DeviceLinkPlant(proxy.address, KEY)
    p.apply(IDEAL)
    first = p.walk(2)
    proxy.set(blackhole=True)
    with pytest.raises(LinkLostError, match="lost"):
        p.walk(500)  # far more than the device walks before the heartbeat timeout
    assert not p.is_linked()
    proxy.set()
    wait_for(p.is_linked, 10, interval_s=0.05, what="the link healed")
    p.apply(IDEAL)  # same set, already applied: nothing re-sent
    more = p.walk(3)
    assert [c.index for c in more] == [first[-1].index + 1 + i for i in range(3)]
    # device time is continuous: the cycles walked during the outage were replayed, none lost
    dt = 1.0 / p.describe().sample_rate_hz
    for a, b in zip([*first, *more], [*first[1:], *more], strict=False):
        assert b.t_s[0] == pytest.approx(a.t_s[-1] + dt)
    s = p.stats()
    assert s["link_losses"] >= 1 and s["handshakes"] >= 2
    p.stop()


def test_unacknowledged_param_set_is_retried_then_surfaced(proxy: FaultProxy) -> None:
    p = DeviceLinkPlant(proxy.address, KEY)
    proxy.set(drop_p=1.0)  # every frame lost, the connection stays up for a moment
    p.apply(IDEAL)  # pending: retried, then left for reconnection (apply does not raise)
    assert p.stats()["param_retries"] >= 1  # (fewer than 3 if the heartbeat timed out first)
    with pytest.raises(LinkLostError, match=r"not acknowledged|lost"):
        p.walk(1)
    proxy.set()
    wait_for(p.is_linked, 10, interval_s=0.05, what="the link back")
    cycles = p.walk(2)  # the pending set went out after reconnection
    assert len(cycles) == 2
    assert emulator_params(proxy) == IDEAL.to_mapping()
    p.stop()


def emulator_params(proxy: FaultProxy) -> object:
    return proxy.log.param_sets[-1]["params"]


def test_a_device_fault_surfaces_as_plant_fault_and_the_knee_goes_safe() -> None:
    fake = FakePlant(seed=2, delay_s=0.02, script={6: "fault"})
    emu = DeviceEmulator(fake, KEY).start()
    try:
        p = DeviceLinkPlant(emu.address, KEY)
        p.apply(IDEAL)
        with pytest.raises(PlantFaultError, match="PLANT_FAULT"):
            p.walk(40)  # the fault comes with the 6th group of 4 cycles, whenever walking began
        assert emu.walker.snapshot()["state"] == "stopped"
        safe = emu.desc.safe_params
        wait_for(lambda: fake.applied[-1:] == [safe], 10, what="the safe set applied")
        p.reset_to_safe()  # a plain safe param_set: walking again under the safe set
        assert len(p.walk(2)) == 2 and p.params == emu.desc.safe_params
        p.stop()
    finally:
        emu.close()


def test_closing_releases_every_file_descriptor() -> None:
    import gc
    import os

    def fds() -> int:
        return len(os.listdir("/proc/self/fd"))

    gc.collect()
    before = fds()
    for i in range(4):
        emu = DeviceEmulator(FakePlant(seed=i, delay_s=0.02), KEY).start()
        proxy = FaultProxy(emu.address).start()
        p = DeviceLinkPlant(proxy.address, KEY)
        p.walk(1)
        p.stop()
        proxy.close()
        emu.close()
    gc.collect()
    assert fds() - before <= 1


def _fake_device(reply: Callable[[dict[str, object]], bytes]) -> tuple[object, str]:
    """A one-message device: answers each hello with reply(hello)."""
    import threading

    from websockets.sync.server import serve

    def handler(ws: object) -> None:
        hello = unseal(KEY.encode(), ws.recv())  # type: ignore[attr-defined]
        ws.send(reply(hello))  # type: ignore[attr-defined]
        time.sleep(0.3)

    server = serve(handler, "127.0.0.1", 0, subprotocols=[SUBPROTOCOL])  # type: ignore[list-item]
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"ws://127.0.0.1:{server.socket.getsockname()[1]}"


def _welcome(hello: dict[str, object], key: bytes, nonce: str | None = None) -> bytes:
    from tests.app.device.test_protocol import _ok

    w = {**_ok("welcome"), "n": 1, "client_nonce": nonce or hello["client_nonce"]}
    fields = {k: v for k, v in w.items() if k not in ("v", "n", "type")}
    return Sender(key).frame("welcome", **fields)


def test_client_rejects_a_replayed_or_forged_welcome() -> None:
    honest, addr = _fake_device(lambda h: _welcome(h, KEY.encode()))
    try:  # the control: a correct welcome links
        DeviceLinkPlant(addr, KEY, timeout_s=5.0).stop()
    finally:
        honest.shutdown()  # type: ignore[attr-defined]
    replay, addr = _fake_device(lambda h: _welcome(h, KEY.encode(), nonce="ab" * 16))
    try:
        with pytest.raises(LinkLostError):  # another nonce: a replayed welcome never links
            DeviceLinkPlant(addr, KEY, timeout_s=1.0)
    finally:
        replay.shutdown()  # type: ignore[attr-defined]
    forged, addr = _fake_device(lambda h: _welcome(h, b"someone-elses-key"))
    try:
        with pytest.raises(DeviceAuthError):
            DeviceLinkPlant(addr, KEY, timeout_s=2.0)
    finally:
        forged.shutdown()  # type: ignore[attr-defined]
