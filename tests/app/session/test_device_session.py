"""A session over the real device link (DeviceLinkPlant -> DeviceEmulator around a fake)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.session.manager import SessionManager
from app.storage.store import Store
from tests.fakes import START, FakePlant
from tests.waiting import wait_for

KEY = "test-pairing-key-0123"


@pytest.fixture
def emulator() -> Iterator[DeviceEmulator]:
    emu = DeviceEmulator(FakePlant(seed=3, delay_s=0.01), KEY).start()
    yield emu
    emu.close()


def test_session_over_device_link_survives_a_dropped_link(
    emulator: DeviceEmulator, tmp_path: Path
) -> None:
    store = Store(tmp_path / "dev.db")
    mgr = SessionManager(store, Bus())
    patient = store.create_patient({"name": "Device patient"})
    s = mgr.create(
        {
            "patient_id": patient["id"],
            "max_updates": 12,
            "initial_params": START.to_mapping(),
            "plant": {
                "kind": "device",
                "address": emulator.address,
                "pairing_key": KEY,
                "timeout_s": 5.0,
            },
        },
        "tester",
    )
    mgr.start(s["id"], "tester")
    wait_for(lambda: store.get_session(s["id"])["update_index"] >= 4, 30, what="update 4")
    emulator.sever()
    end = mgr.wait(s["id"], 60)
    assert end["update_index"] == 12, end
    ups = store.list_updates(s["id"])
    assert [u["update_index"] for u in ups] == list(range(1, 13))
    assert len(store.list_samples(s["id"])) == 11 * 4
    kinds = [e["kind"] for e in store.list_events(s["id"])]
    assert kinds.index("link_lost") < kinds.index("link_restored")
    mgr.shutdown()
    store.close()
