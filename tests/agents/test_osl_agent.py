"""kneetune against the OSL agent (agents/osl) over the real device protocol, end to end.

The agent runs as a separate process in its own venv (agents/osl/.venv, opensourceleg 3.5.0
with numpy < 2; `make osl-venv` creates it and `make test` does first), offline: the SDK's
offline actuator and a replayed gait. kneetune drives it through DeviceLinkPlant and the
SessionManager exactly as it drives a prosthesis. The agent logs every parameter set it
received (--audit-log); the test checks them against the bounds the agent declared.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from app.bus import Bus
from app.device.plant import DeviceLinkPlant
from app.errors import ConflictError
from app.session.manager import SessionManager
from app.storage.store import Store
from plant.conformance import check_plant
from plant.types import ImpedanceParams, PlantFaultError
from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[2]
AGENT_DIR = ROOT / "agents" / "osl"
AGENT_PY = AGENT_DIR / ".venv" / "bin" / "python"
KEY = "osl-e2e-pairing-key"
SPEED = 4.0
"""Replay speed of the offline agent (x real time); its samples stay at 200 Hz."""

pytestmark = pytest.mark.skipif(
    not AGENT_PY.exists(),
    reason="the OSL agent's own venv agents/osl/.venv is missing: `make osl-venv` creates it "
    "(`make test` does so before running this suite)",
)


@dataclass
class AgentProc:
    proc: subprocess.Popen[bytes]
    address: str
    audit: Path
    stats: Path
    log: Path

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        rows = [json.loads(ln) for ln in self.audit.read_text().splitlines() if ln.strip()]
        return [r for r in rows if kind is None or r["event"] == kind]


def _wait(pred: Any, timeout_s: float, what: str) -> None:
    wait_for(pred, timeout_s, interval_s=0.02, what=what)


def spawn_agent(tmp_path: Path, *extra: str) -> contextlib.AbstractContextManager[AgentProc]:
    """The agent process (offline, replayed gait) with `extra` command-line options."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    return _run_agent(tmp_path, "--offline", "--speed", str(SPEED), *extra)


@contextlib.contextmanager
def _run_agent(tmp_path: Path, *mode: str) -> Iterator[AgentProc]:
    """The agent in a subprocess (`mode`: its knee arguments), until it listens."""
    ready, log = tmp_path / "ready.json", tmp_path / "agent.log"
    a = AgentProc(None, "", tmp_path / "audit.jsonl", tmp_path / "stats.json", log)  # type: ignore[arg-type]
    # the agent's own environment: kneetune's PYTHONPATH would let it import kneetune
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    cmd = [
        str(AGENT_PY), "-m", "osl_agent", *mode, "--port", "0", "--pairing-key", KEY,
        "--audit-log", str(a.audit), "--ready-file", str(ready),
        "--stats-file", str(a.stats), "--log-dir", str(tmp_path / "sdk-logs"),
    ]  # fmt: skip
    with log.open("wb") as out:
        a.proc = subprocess.Popen(cmd, cwd=AGENT_DIR, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        _wait(lambda: ready.exists() or a.proc.poll() is not None, 60, "the agent to listen")
        assert a.proc.poll() is None, f"the agent exited: {log.read_text()[-3000:]}"
        a.address = json.loads(ready.read_text())["address"]
        yield a
    finally:
        if a.proc.poll() is None:
            a.proc.send_signal(signal.SIGTERM)  # the SDK loop's handler: a clean stop
            try:
                a.proc.wait(15)
            except subprocess.TimeoutExpired:
                a.proc.kill()
                a.proc.wait(5)
        tail = log.read_text().splitlines()
        print(
            "\nagent:",
            *[ln for ln in tail if "control loop" in ln or "cycles at" in ln],
            sep="\n  ",
        )


@pytest.fixture
def agent(tmp_path: Path) -> Iterator[AgentProc]:
    with spawn_agent(tmp_path) as a:
        yield a


def _bounds_violations(bounds: dict[str, Any], params: dict[str, Any]) -> list[str]:
    return [
        f"{p}.{k}={v}"
        for p, row in params.items()
        for k, v in row.items()
        if not bounds[p][k][0] <= v <= bounds[p][k][1]
    ]


def _start_session(
    agent: AgentProc, store: Store, mgr: SessionManager, max_updates: int
) -> dict[str, Any]:
    """A tuning session on the agent from its own safe set (no initial_params), started."""
    patient = store.create_patient({"name": "OSL bench"})
    spec = {
        "patient_id": patient["id"], "max_updates": max_updates, "cycles_per_update": 2,
        "plant": {"kind": "device", "address": agent.address, "pairing_key": KEY},
    }  # fmt: skip
    s = mgr.create(spec, "tester")
    mgr.start(s["id"], "tester")
    return s


def test_tuning_session_against_the_agent(agent: AgentProc, tmp_path: Path) -> None:
    probe = DeviceLinkPlant(agent.address, KEY)
    desc = probe.describe()
    assert desc.name.startswith("OSL-knee") and desc.sample_rate_hz == 200.0
    bounds = desc.bounds.to_mapping()
    probe.stop()

    store = Store(tmp_path / "osl.db")
    mgr = SessionManager(store, Bus())
    try:
        s = _start_session(agent, store, mgr, max_updates=12)
        end = mgr.wait(s["id"], 180)
        assert end["update_index"] == 12, end
        assert [u["update_index"] for u in store.list_updates(s["id"])] == list(range(1, 13))
    finally:
        mgr.shutdown()
        store.close()

    sets = agent.events("param_set")
    accepted = [e for e in sets if e["accepted"]]
    assert len({json.dumps(e["params"], sort_keys=True) for e in accepted}) >= 10, sets
    offending = [(e["seq"], _bounds_violations(bounds, e["params"])) for e in sets]
    assert [o for o in offending if o[1]] == [], "a set outside the agent's bounds reached it"
    assert not [e for e in sets if e.get("code") == "OUT_OF_BOUNDS"]


def test_dashboard_estop_and_the_emergency_stop_latch(agent: AgentProc, tmp_path: Path) -> None:
    store = Store(tmp_path / "osl.db")
    mgr = SessionManager(store, Bus())
    try:
        s = _start_session(agent, store, mgr, max_updates=200)
        _wait(lambda: store.get_session(s["id"])["update_index"] >= 2, 60, "two updates")
        n_before = len(agent.events())
        after = mgr.estop(s["id"], "clinician")
        assert after["state"] == "estopped" and "emergency stop" in after["reason"]
        mgr.wait(s["id"], 30)
    finally:
        mgr.shutdown()
        store.close()
    # the dashboard e-stop reached the agent: it stopped on its safe set, no set came after
    tail = agent.events()[n_before:]
    stops = [e for e in tail if e["event"] == "stop"]
    assert stops and stops[-1]["state"] in ("stopped", "estopped")
    last_stop = tail.index(stops[-1])
    assert not [e for e in tail[last_stop:] if e["event"] == "param_set" and e["accepted"]]
    # if the dashboard e-stop is sent as an emergency stop, the agent latches it and nothing
    # kneetune does while the session winds down may release it: in protocol v1 an accepted
    # reset_to_safe is the release, so none may follow (only a clinician's explicit release)
    emergency = [i for i, e in enumerate(tail) if e["event"] == "stop" and e["emergency"]]
    if emergency:
        after_estop = tail[emergency[0] :]
        assert all(e["latched"] for e in after_estop if e["event"] == "stop")
        assert not [e for e in after_estop if e["event"] == "reset_to_safe" and e["accepted"]]

    # the protocol's emergency stop (what the dashboard e-stop sends as `stop` emergency=true)
    plant = DeviceLinkPlant(agent.address, KEY)
    try:
        assert plant.emergency_stop() is True  # acknowledged by the agent
        stop = agent.events("stop")[-1]
        assert stop["emergency"] and stop["latched"] and stop["state"] == "estopped"
        safe = plant.describe().safe_params
        other = ImpedanceParams.from_array(safe.to_array() * 0.98)
        n_sets = len(agent.events("param_set"))
        with pytest.raises(PlantFaultError, match="emergency-stopped"):
            plant.apply(other)
        # refused by the client while latched, or sent and refused by the agent: never applied
        new_sets = agent.events("param_set")[n_sets:]
        assert all(not e["accepted"] and e.get("code") == "ESTOPPED" for e in new_sets)
    finally:
        plant.stop()  # a plain stop: the latch stays
    again = DeviceLinkPlant(agent.address, KEY)  # a new connection: still latched
    try:
        assert again.link.latched()
        with pytest.raises(PlantFaultError, match="emergency-stopped"):
            again.walk(1)
        again.release_emergency_stop()  # the explicit release (docs/device-protocol.md)
        assert not again.link.latched() and len(again.walk(1)) == 1
    finally:
        again.stop()


def test_device_link_plant_on_the_agent_conforms(agent: AgentProc) -> None:
    check_plant(lambda: DeviceLinkPlant(agent.address, KEY))
    sets = agent.events("param_set")
    assert [e["code"] for e in sets if not e["accepted"]] == []  # refused by the client first
    assert agent.proc.poll() is None


def test_a_not_ready_agent_tells_kneetune_why(tmp_path: Path) -> None:
    """The hardware path on the SDK's offline devices, without a calibration file: kneetune
    refuses to build a plant on it and says what to fix at the device."""
    eye = [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
    cfg = tmp_path / "config.json"
    cfg.write_text(json.dumps({"hardware": {"loadcell_calibration": eye}}))
    missing = tmp_path / "calibration.json"
    with _run_agent(tmp_path, "--sdk-offline", "--config", str(cfg), "--calibration",
                    str(missing)) as agent:  # fmt: skip
        with pytest.raises(PlantFaultError, match="is not ready: no calibration file") as e:
            DeviceLinkPlant(agent.address, KEY)
        assert "osl_agent calibrate" in str(e.value)
        assert agent.events("hello")[0]["state"] == "idle"
        # a session on it does not start, and the clinician is told why
        store = Store(tmp_path / "osl.db")
        mgr = SessionManager(store, Bus())
        try:
            with pytest.raises(ConflictError, match="not ready: no calibration file"):
                _start_session(agent, store, mgr, max_updates=2)
        finally:
            mgr.shutdown()
            store.close()


def test_a_deployed_set_is_the_agents_everyday_set_after_a_restart(tmp_path: Path) -> None:
    """Stop a session on the agent, deploy the tuned set: the agent (--everyday-file) stores
    it; after a restart of the agent process it walks on it, and the next session starts
    from it."""
    everyday = tmp_path / "everyday.json"
    store = Store(tmp_path / "osl.db")
    mgr = SessionManager(store, Bus())
    try:
        with spawn_agent(tmp_path / "first", "--everyday-file", str(everyday)) as a:
            s = _start_session(a, store, mgr, max_updates=50)
            _wait(lambda: store.get_session(s["id"])["update_index"] >= 2, 120, "2 updates")
            mgr.stop(s["id"], "clin")
            opts = mgr.deploy_options(s["id"])
            assert opts["lasts"] == "everyday"
            tuned = ImpedanceParams.from_mapping(opts["choices"]["tuned"]["params"])
            mgr.deploy(s["id"], "tuned", tuned, "clin")
            ev = [e for e in store.list_events(s["id"]) if e["kind"] == "deployed"][-1]
            assert ev["details"]["lasts"] == "everyday"
            assert ev["details"]["everyday_params"] == tuned.to_mapping()
            assert "stop" not in [e["event"] for e in a.events()][-3:]  # it keeps walking
        with spawn_agent(tmp_path / "second", "--everyday-file", str(everyday)) as b:
            probe = DeviceLinkPlant(b.address, KEY)
            try:
                assert probe.holds() == tuned and probe.everyday() == tuned
            finally:
                probe.close()
            nxt = _start_session(b, store, mgr, max_updates=1)
            mgr.wait(nxt["id"], 120)
            started = next(e for e in store.list_events(nxt["id"]) if e["kind"] == "started")
            assert started["details"]["knee_params"] == tuned.to_mapping()
    finally:
        mgr.shutdown()
        store.close()
