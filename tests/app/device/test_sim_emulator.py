"""End to end with the MuJoCo walker: the `device-emulator` command serving SimPlant, a
DeviceLinkPlant conformance run, and a tuning session through SessionManager during which
the emulator process is killed (SIGKILL) and restarted."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.device.plant import DeviceLinkPlant
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store
from plant.conformance import check_plant
from sim.params import DEFAULT_BOUNDS, START_PARAMS
from sim.plant import SimPlant
from tests.app.device.conftest import KEY
from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def sim_emulator() -> Iterator[DeviceEmulator]:
    emu = DeviceEmulator(SimPlant("default", seed=3, pace=30.0), KEY).start()
    yield emu
    emu.close()


def test_device_link_over_the_mujoco_walker_conforms(sim_emulator: DeviceEmulator) -> None:
    check_plant(lambda: DeviceLinkPlant(sim_emulator.address, KEY))
    p = DeviceLinkPlant(sim_emulator.address, KEY)
    assert p.describe().bounds == DEFAULT_BOUNDS
    p.apply(START_PARAMS)
    cycles = p.walk(3)
    assert all(c.ok and 0.9 < c.duration_s < 1.6 for c in cycles)
    assert max(cycles[0].knee_angle_deg) > 30  # a swing-flexion peak: it really walks
    p.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spawn(port: int) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "app", "device-emulator", "--port", str(port),
           "--pairing-key", KEY, "--speed", "25", "--seed", "2"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert "listening on ws://127.0.0.1:" in line, line
    return proc


@pytest.mark.slow
def test_session_through_the_emulator_process_survives_a_kill(tmp_path: Path) -> None:
    port = _free_port()
    procs = [_spawn(port)]
    store, bus = Store(tmp_path / "k.db"), Bus(history=5000)
    mgr = SessionManager(store, bus, Settings(link_poll_s=0.05))
    try:
        patient = store.create_patient({"name": "Sim Device Patient", "side": "right"})
        spec = {
            "patient_id": patient["id"], "initial_params": START_PARAMS.to_mapping(),
            "max_updates": 8, "seed": 1,
            "plant": {"kind": "device", "address": f"ws://127.0.0.1:{port}", "pairing_key": KEY},
        }  # fmt: skip
        sid = mgr.create(spec, "tester")["id"]
        mgr.start(sid, "tester")
        wait_for(lambda: store.get_session(sid)["update_index"] >= 3, 60, what="update 3")
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait(10)
        wait_for(lambda: store.get_session(sid)["state"] == "paused", 30, what="pause on death")
        row = store.get_session(sid)
        assert row["reason"] == "link lost"
        stalled, n_events = row["update_index"], len(store.list_events(sid))
        respawned_at = time.time()  # Unix s, like the event rows
        procs.append(_spawn(port))
        s = mgr.wait(sid, 90)
    finally:
        mgr.shutdown()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(10)
    # 8 updates cannot succeed (success needs 8 in target of the last 10)
    assert (s["state"], s["reason"], s["update_index"]) == ("failed", "max updates reached", 8)
    assert [u["update_index"] for u in store.list_updates(sid)] == list(range(1, 9))
    assert len(store.list_cycles(sid)) == 32
    kinds = [e["kind"] for e in store.list_events(sid)]
    assert "link_lost" in kinds and "link_restored" in kinds
    # held while the device was dead: restored at the same update once it was back, and the
    # next update committed only after that
    restored = [e for e in store.list_events(sid)[n_events:] if e["kind"] == "link_restored"]
    assert restored[0]["update_index"] == stalled and restored[0]["created_at"] >= respawned_at
    assert store.list_updates(sid)[stalled]["created_at"] >= restored[0]["created_at"]
    store.close()
