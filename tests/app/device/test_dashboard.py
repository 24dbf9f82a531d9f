"""The dashboard's API drives a "device" end to end: the real server app and SessionManager,
DeviceLinkPlant, the fault proxy and the emulator serving the MuJoCo walker. The link is
lost (the session shows paused / "link lost"), comes back (running again), and the
clinician's emergency stop leaves the knee latched on its safe parameters."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.device.emulator import DeviceEmulator
from app.device.proxy import FaultProxy
from sim.params import START_PARAMS
from sim.plant import SimPlant
from tests.app.device.conftest import KEY
from tests.server.conftest import CLINICIAN, login, make_app
from tests.waiting import wait_for


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[TestClient, DeviceEmulator, FaultProxy]]:
    emu = DeviceEmulator(SimPlant("default", seed=5, pace=25.0), KEY).start()
    proxy = FaultProxy(emu.address, seed=3).start()
    app: FastAPI = make_app(tmp_path)  # the default plant factory: app.session.plants.make_plant
    try:
        yield login(TestClient(app), CLINICIAN), emu, proxy
    finally:
        app.state.ctx.manager.shutdown()
        app.state.ctx.store.close()
        proxy.close()
        emu.close()


def _until(client: TestClient, sid: str, pred: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
    def reached() -> dict[str, Any] | None:
        s: dict[str, Any] = client.get(f"/api/sessions/{sid}").json()
        return s if pred(s) else None

    return wait_for(reached, 30, interval_s=0.05, what=f"session {sid} to reach {pred}")


def test_dashboard_drives_the_device_through_link_loss_and_estop(
    rig: tuple[TestClient, DeviceEmulator, FaultProxy],
) -> None:
    client, emu, proxy = rig
    pid = client.post("/api/patients", json={"name": "Device Ann"}).json()["id"]
    spec = {
        "patient_id": pid, "max_updates": 200, "initial_params": START_PARAMS.to_mapping(),
        "plant": {"kind": "device", "address": proxy.address, "pairing_key": KEY},
    }  # fmt: skip
    r = client.post("/api/sessions", json=spec)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    _until(client, sid, lambda s: s["update_index"] >= 2)

    proxy.set(blackhole=True)
    s = _until(client, sid, lambda s: s["state"] == "paused")
    assert s["reason"] == "link lost"
    proxy.set()
    s = _until(client, sid, lambda s: s["state"] == "running")
    k = s["update_index"]
    _until(client, sid, lambda s: s["update_index"] > k)

    r = client.post(f"/api/sessions/{sid}/estop")
    assert r.status_code == 200 and r.json()["state"] == "estopped"
    assert r.json()["estop"]["confirmed"] is True  # acknowledged before the reply
    snap = emu.walker.snapshot()
    assert snap["state"] == "estopped" and snap["latched"]
    assert snap["params"] == emu.desc.safe_params.to_mapping()
    kinds = [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    assert {"link_lost", "link_restored", "estop"} <= set(kinds)
    assert not [r for r in emu.log.refused if r[1] == "OUT_OF_BOUNDS"]
