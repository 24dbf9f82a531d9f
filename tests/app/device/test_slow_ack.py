"""A device that acknowledges parameter sets only after 3 s still tunes: the client's
acknowledgment window adapts (doubling per attempt that timed out, then 3 x the latency it
measured, at most ACK_WINDOW_MAX_S), so the link never flips lost/restored. The e-stop path
keeps its own fixed wait."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store
from tests.app.device.conftest import KEY
from tests.fakes import START, FakePlant

ACK_DELAY_S = 3.0


class _Delayed(Exception):
    def __init__(self, ack: dict[str, Any]) -> None:
        self.ack = ack


class SlowDevice(DeviceEmulator):
    """The emulator with one trait: every param_ack leaves ACK_DELAY_S after the set came."""

    def _param(self, msg: dict[str, Any]) -> dict[str, Any]:
        raise _Delayed(super()._param(msg))

    def _receive(self, conn: Any, frame: bytes) -> None:
        try:
            super()._receive(conn, frame)
        except _Delayed as d:
            self._loop.call_later(ACK_DELAY_S, conn.post, "param_ack", d.ack, True)


def test_a_device_that_acknowledges_after_3_s_still_tunes(tmp_path: Path) -> None:
    emu = SlowDevice(FakePlant(seed=4, delay_s=0.01), KEY).start()
    store = Store(tmp_path / "k.db")
    mgr = SessionManager(store, Bus(history=500), Settings(link_poll_s=0.02))
    try:
        pid = store.create_patient({"name": "Slow"})["id"]
        device = {"kind": "device", "address": emu.address, "pairing_key": KEY}
        spec = {"patient_id": pid, "max_updates": 3, "initial_params": START.to_mapping(),
                "plant": device}  # fmt: skip
        sid = mgr.create(spec, "clin")["id"]
        mgr.start(sid, "clin")
        end = mgr.wait(sid, 90)
        kinds = [e["kind"] for e in store.list_events(sid)]
        assert end["update_index"] == 3, (end["state"], end["reason"], kinds)
        assert "link_lost" not in kinds, kinds
    finally:
        mgr.shutdown()
        store.close()
        emu.close()
