"""Deploying the result (docs/dev/app.md "Deploying the result"), end to end on the MuJoCo sim in
process and on the device emulator over the device link: a success or a stop leaves the knee
walking on the set in force (not its safe set); the clinician then puts the tuned, best or
starting set on the knee after reviewing its values; a device that stores an everyday set
keeps it across a restart and the next session starts from it; a device without the
capability keeps the set until it is switched off, and the event says so."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.device.plant import DeviceLinkPlant
from app.errors import ConflictError, InvalidInputError
from app.session.manager import SessionManager
from app.session.plants import make_plant
from app.settings import Settings
from app.storage.store import Store
from plant.types import ImpedanceParams, PhaseParams
from sim.params import START_PARAMS
from sim.plant import SimPlant
from tests.app.device.conftest import KEY
from tests.waiting import wait_for

PACE = 12.0  # x real time: a cycle in about 0.1 s
MINE = START_PARAMS.replace_phase("STF", PhaseParams(4.5, 12.0, 0.05))


def until(pred: Callable[[], Any], what: str, timeout_s: float = 60.0) -> Any:
    return wait_for(pred, timeout_s, interval_s=0.02, what=what)


class Rig:
    """A manager whose factory builds real plants (make_plant) and keeps each one."""

    def __init__(self, tmp: Path) -> None:
        self.store = Store(tmp / "k.db")
        self.plants: list[Any] = []

        def factory(spec: Any, patient: Any, mode: str, seed: int, sid: str) -> Any:
            p = make_plant(spec, patient, mode, seed, sid)
            self.plants.append(p)
            return p

        self.mgr = SessionManager(
            self.store, Bus(history=5000), Settings(link_poll_s=0.05), plant_factory=factory
        )
        self.patient = self.store.create_patient({"name": "Deploy", "side": "right"})["id"]

    def run_and_stop(self, plant: dict[str, Any], updates: int = 2, **kw: Any) -> str:
        """A session walked for `updates` updates, overridden to MINE, then stopped."""
        spec = {"patient_id": self.patient, "plant": plant, "max_updates": 200, **kw}
        sid: str = self.mgr.create(spec, "tester")["id"]
        self.mgr.start(sid, "tester")
        until(lambda: self.store.get_session(sid)["update_index"] >= updates, "updates")
        self.mgr.override(sid, MINE, "clin")
        until(lambda: self.mgr.get(sid).get("params") == MINE.to_mapping(), "the override")
        self.mgr.stop(sid, "clin")
        assert self.store.get_session(sid)["state"] == "stopped"
        return sid

    def event(self, sid: str, kind: str) -> dict[str, Any]:
        return [e for e in self.store.list_events(sid) if e["kind"] == kind][-1]


def _sim() -> dict[str, Any]:
    return {"kind": "sim", "preset": "default", "pace": None}


def test_a_stop_leaves_the_sim_knee_on_the_tuned_set_then_the_chosen_set(tmp_path: Path) -> None:
    r = Rig(tmp_path)
    sid = r.run_and_stop(_sim(), initial_params=START_PARAMS.to_mapping())
    plant = r.plants[0]
    assert isinstance(plant, SimPlant)
    # the knee keeps walking on the set in force, not the safe set
    assert plant.commands[-1] == "hold" and plant.holds() == MINE
    assert r.mgr.get(sid)["knee_params"] == MINE.to_mapping()
    stopped = r.event(sid, "stopped")
    assert stopped["details"]["knee_params"] == MINE.to_mapping()
    assert "the knee keeps walking on: STF K 4.500 Nm/deg, θe 12.00 deg" in stopped["message"]

    opts = r.mgr.deploy_options(sid)
    assert opts["deployable"] and set(opts["choices"]) == {"tuned", "best", "start"}
    assert opts["choices"]["tuned"]["params"] == MINE.to_mapping()
    assert opts["choices"]["start"]["params"] == START_PARAMS.to_mapping()
    assert opts["knee_params"] == MINE.to_mapping()
    assert opts["lasts"] == "simulation" and "simulated knee" in opts["lasts_text"]

    with pytest.raises(InvalidInputError):  # the review must show exactly what is deployed
        r.mgr.deploy(sid, "start", MINE, "clin")
    assert len(r.plants) == 1  # refused before the knee was reached
    out = r.mgr.deploy(sid, "start", START_PARAMS, "clin")
    knee = r.plants[-1]
    assert isinstance(knee, SimPlant) and knee.holds() == START_PARAMS
    assert knee.received[-1] == START_PARAMS and knee.commands[-1] == "hold"
    assert out["knee_params"] == START_PARAMS.to_mapping()
    ev = r.event(sid, "deployed")
    assert ev["details"]["choice"] == "start" and ev["details"]["lasts"] == "simulation"
    assert ev["details"]["knee_params"] == START_PARAMS.to_mapping()
    k = START_PARAMS["STF"].k_nm_per_deg
    assert ev["message"].startswith(f"the knee keeps the starting set: STF K {k:.3f} Nm/deg")
    assert r.mgr.deploy_options(sid)["deployed"]["choice"] == "start"
    assert [a["action"] for a in r.store.list_audit(sid)][-2:] == ["session.stop", "session.deploy"]

    # the best set seen is one the knee walked: the start set or one applied after an update
    best = opts["choices"]["best"]
    walked = [START_PARAMS.to_mapping()] + [u["params"] for u in r.store.list_updates(sid)]
    assert best["params"] in walked and best["update_index"] >= 1


def test_the_next_sim_session_starts_from_the_deployed_set(tmp_path: Path) -> None:
    r = Rig(tmp_path)
    sid = r.run_and_stop(_sim(), updates=1)
    r.mgr.deploy(sid, "tuned", MINE, "clin")
    nxt = r.mgr.create({"patient_id": r.patient, "plant": _sim(), "max_updates": 3}, "tester")
    assert nxt["spec"]["initial_params"] == MINE.to_mapping()
    r.mgr.start(nxt["id"], "tester")
    r.mgr.wait(nxt["id"], 120)
    first = r.plants[-1]
    assert isinstance(first, SimPlant) and first.received[0] == MINE
    started = r.event(nxt["id"], "started")
    assert started["details"]["knee_params"] == MINE.to_mapping()


def test_only_a_succeeded_or_stopped_session_deploys(tmp_path: Path) -> None:
    r = Rig(tmp_path)
    spec = {"patient_id": r.patient, "plant": _sim(), "max_updates": 200}
    sid = r.mgr.create(spec, "tester")["id"]
    r.mgr.start(sid, "tester")
    until(lambda: r.store.get_session(sid)["update_index"] >= 1, "an update")
    r.mgr.estop(sid, "clin")
    r.mgr.wait(sid, 30)
    opts = r.mgr.deploy_options(sid)
    assert not opts["deployable"] and opts["knee_params"] == START_PARAMS.to_mapping()
    with pytest.raises(ConflictError) as e:
        r.mgr.deploy(sid, "tuned", START_PARAMS, "clin")
    assert e.value.field == "state"
    latched = r.plants[0]
    assert latched.is_latched() and latched.holds() == START_PARAMS  # the e-stop's safe set


def _device(emu: DeviceEmulator) -> dict[str, Any]:
    return {"kind": "device", "address": emu.address, "pairing_key": KEY}


def test_a_device_with_an_everyday_set_keeps_it_across_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "everyday.json"
    emu = DeviceEmulator(SimPlant("default", seed=3, pace=PACE), KEY, everyday_path=path).start()
    try:
        r = Rig(tmp_path)
        sid = r.run_and_stop(_device(emu), updates=1, initial_params=START_PARAMS.to_mapping())
        # no stop frame at the end: the device keeps walking on the set in force
        assert [t for t, _ in emu.log.received][-1] != "stop"
        until(lambda: emu.walker.snapshot()["params"] == MINE.to_mapping(), "MINE on the knee")
        assert r.mgr.deploy_options(sid)["lasts"] == "everyday"  # told before deploying
        r.mgr.deploy(sid, "tuned", MINE, "clin")
        ev = r.event(sid, "deployed")
        assert ev["details"]["lasts"] == "everyday"
        assert ev["details"]["everyday_params"] == MINE.to_mapping()
        assert "stored on the knee as its everyday set" in ev["message"]
        assert ("everyday_store", {"params": MINE.to_mapping()}) in emu.log.received
    finally:
        emu.close()
    # power cycle: a new device process on the same file boots on the everyday set
    emu = DeviceEmulator(SimPlant("default", seed=4, pace=PACE), KEY, everyday_path=path).start()
    try:
        assert emu.walker.snapshot()["params"] == MINE.to_mapping()
        plant = DeviceLinkPlant(emu.address, KEY)
        try:
            assert "everyday_set" in plant.describe().capabilities
            assert plant.holds() == MINE and plant.everyday() == MINE
        finally:
            plant.close()
        # the next visit starts from what the knee holds
        r2 = Rig(tmp_path / "second")
        spec = {"patient_id": r2.patient, "plant": _device(emu), "max_updates": 1}
        nxt = r2.mgr.create(spec, "tester")["id"]
        r2.mgr.start(nxt, "tester")
        r2.mgr.wait(nxt, 60)
        assert r2.event(nxt, "started")["details"]["knee_params"] == MINE.to_mapping()
        # its safety resets go back to that set, also after a resume (the snapshot keeps it)
        assert (r2.store.engine_state(nxt) or {})["safe"] == MINE.to_mapping()
        sets = [f["params"] for t, f in emu.log.received if t == "param_set"]
        assert sets and sets[0] == MINE.to_mapping()
    finally:
        emu.close()


def test_a_device_without_an_everyday_set_keeps_it_until_power_off(tmp_path: Path) -> None:
    emu = DeviceEmulator(SimPlant("default", seed=3, pace=PACE), KEY).start()
    try:
        r = Rig(tmp_path)
        sid = r.run_and_stop(_device(emu), updates=1, initial_params=START_PARAMS.to_mapping())
        # never while another session holds the link to the same knee
        spec = {"patient_id": r.patient, "plant": _device(emu), "max_updates": 200}
        busy = r.mgr.create(spec, "tester")["id"]
        r.mgr.start(busy, "tester")
        until(lambda: r.store.get_session(busy)["update_index"] >= 1, "the other session")
        links = emu.log.connections
        with pytest.raises(ConflictError) as e:
            r.mgr.deploy(sid, "start", START_PARAMS, "clin")
        assert e.value.field == "plant" and emu.log.connections == links
        r.mgr.stop(busy, "tester")
        opts = r.mgr.deploy_options(sid)
        assert opts["lasts"] == "until_power_off" and "switched off" in opts["lasts_text"]
        r.mgr.deploy(sid, "start", START_PARAMS, "clin")
        until(lambda: emu.walker.snapshot()["params"] == START_PARAMS.to_mapping(), "start set")
        ev = r.event(sid, "deployed")
        assert ev["details"]["lasts"] == "until_power_off"
        assert ev["details"]["everyday_params"] is None
        assert "lasts until the knee is switched off" in ev["message"]
        received = [t for t, _ in emu.log.received]
        assert "everyday_store" not in received and received[-1] == "param_set"
        assert emu.walker.snapshot()["state"] == "walking"  # no stop: it keeps walking
        # the knee walks on the deployed set, so the emergency stop still reaches and latches it
        out = r.mgr.estop(sid, "clin")
        assert out["state"] == "estopped" and out["estop"]["confirmed"] is True
        snap = emu.walker.snapshot()
        assert snap["latched"] and snap["params"] == emu.desc.safe_params.to_mapping()
        assert r.mgr.get(sid)["knee_params"] == emu.desc.safe_params.to_mapping()
        with pytest.raises(ConflictError):  # latched: nothing is deployed over the e-stop
            r.mgr.deploy(sid, "start", START_PARAMS, "clin")
    finally:
        emu.close()


def test_the_emulator_refuses_an_everyday_set_outside_its_bounds(tmp_path: Path) -> None:
    path = tmp_path / "e.json"
    emu = DeviceEmulator(SimPlant("default", seed=3, pace=PACE), KEY, everyday_path=path).start()
    try:
        plant = DeviceLinkPlant(emu.address, KEY)
        try:
            assert plant.everyday() is None
            bad = {**MINE.to_mapping()}
            bad["STF"] = {**bad["STF"], "k_nm_per_deg": 99.0}
            reply = plant.link.everyday_request("everyday_store", {"params": bad}, 2.0)
            assert not reply["accepted"] and reply["code"] == "OUT_OF_BOUNDS"
            assert "STF" in reply["detail"] and not path.exists()
            assert plant.store_everyday(MINE) == MINE
            assert ImpedanceParams.from_mapping(json.loads(path.read_text())["params"]) == MINE
        finally:
            plant.close()
    finally:
        emu.close()
