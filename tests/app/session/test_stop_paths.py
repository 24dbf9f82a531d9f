"""Every stop path end to end, against the MuJoCo sim in process and against the device
emulator (serving the same walker) over the device link: the dashboard e-stop, a device fault,
the knee's own e-stop, an e-stop while the link is down, and failure cleanup. Each asserts what
the plant received (SimPlant.commands; the emulator's log of wire frames) and that a latch
holds, through reconnection and a new session, until the clinician's explicit release."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.device.proxy import FaultProxy
from app.errors import ConflictError
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store
from sim.params import START_PARAMS
from sim.plant import SimPlant
from tests.app.device.conftest import KEY
from tests.waiting import wait_for

PACE = 12.0  # x real time: a cycle in about 0.1 s


def until(pred: Callable[[], Any], timeout_s: float = 30.0, what: str = "condition") -> Any:
    return wait_for(pred, timeout_s, interval_s=0.02, what=what)


class Rig:
    """A SessionManager on a temporary database, plus (kind "device") an emulator serving
    SimPlant behind a fault proxy."""

    def __init__(self, tmp: Path, kind: str) -> None:
        self.kind = kind
        self.store = Store(tmp / "k.db")
        self.bus = Bus(history=5000)
        self.mgr = SessionManager(self.store, self.bus, Settings(link_poll_s=0.05))
        self.patient = self.store.create_patient({"name": "Stop Paths", "side": "right"})["id"]
        self.emu: DeviceEmulator | None = None
        self.proxy: FaultProxy | None = None
        if kind == "device":
            self.emu = DeviceEmulator(SimPlant("default", seed=3, pace=PACE), KEY).start()
            self.proxy = FaultProxy(self.emu.address, seed=1).start()

    def session(self, **kw: Any) -> str:
        plant: dict[str, Any] = (
            {"kind": "sim", "preset": "default", "pace": PACE}
            if self.kind == "sim"
            else {"kind": "device", "address": self.proxy_address, "pairing_key": KEY}
        )
        spec = {"patient_id": self.patient, "plant": plant, "max_updates": 200,
                "initial_params": START_PARAMS.to_mapping(), **kw}  # fmt: skip
        sid: str = self.mgr.create(spec, "tester")["id"]
        self.mgr.start(sid, "tester")
        return sid

    @property
    def proxy_address(self) -> str:
        assert self.proxy is not None
        return self.proxy.address

    def running(self, sid: str, updates: int = 1) -> None:
        until(lambda: self.store.get_session(sid)["update_index"] >= updates, what="updates")

    def wire(self) -> list[tuple[str, dict[str, Any]]]:
        """Frames the emulated device received (no heartbeats, no resend requests)."""
        assert self.emu is not None
        return [(t, f) for t, f in self.emu.log.received if t != "resend"]

    def sim(self, sid: str) -> SimPlant:
        p = self.mgr.plant_of(sid)
        assert isinstance(p, SimPlant)
        return p

    def kinds(self, sid: str) -> list[str]:
        return [e["kind"] for e in self.store.list_events(sid)]

    def close(self) -> None:
        self.mgr.shutdown()
        self.store.close()
        if self.proxy is not None:
            self.proxy.close()
        if self.emu is not None:
            self.emu.close()


@pytest.fixture(params=["sim", "device"])
def rig(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path, request.param)
    yield r
    r.close()


def _release(rig: Rig, sid: str) -> None:
    """The explicit release: what the UI showed must be the knee's safe set."""
    s = rig.mgr.get(sid)
    assert s["state"] == "estopped" and s["safety"]["latched"]
    from plant.types import ImpedanceParams

    shown = ImpedanceParams.from_mapping(s["safety"]["release_params"])
    rig.mgr.release_estop(sid, shown, s["safety"]["latch"], "clin")
    after = rig.mgr.get(sid)
    assert not after["safety"]["latched"] and "estop_released" in rig.kinds(sid)


def _latch_holds(rig: Rig, sid: str, sim: SimPlant | None) -> None:
    """The latch holds once everything automatic is over (the engine thread has ended; over the
    link, the session's client has closed its connection), and a new session on the knee does
    not clear it either."""
    if rig.kind == "sim":
        assert sim is not None and sim.is_latched()
        assert "release_emergency_stop" not in sim.commands
        assert "reset_to_safe" not in sim.commands
    else:
        assert rig.emu is not None
        emu = rig.emu
        until(lambda: not emu.has_client, what="the session's link closed")
        snap = emu.walker.snapshot()
        assert snap["latched"] and snap["state"] == "estopped"
        assert snap["params"] == rig.emu.desc.safe_params.to_mapping()
        assert "reset_to_safe" not in [t for t, _ in rig.wire()]
        # a new session on the knee is refused: the latched session holds it until its release
        with pytest.raises(ConflictError, match="one knee has one controller"):
            rig.session()
        assert rig.emu.walker.snapshot()["latched"]
        assert "reset_to_safe" not in [t for t, _ in rig.wire()]


def test_dashboard_estop_latches_until_the_release(rig: Rig) -> None:
    sid = rig.session()
    rig.running(sid)
    sim = rig.sim(sid) if rig.kind == "sim" else None
    n0 = len(rig.wire()) if rig.kind == "device" else 0
    out = rig.mgr.estop(sid, "clin")
    assert out["state"] == "estopped" and out["estop"]["confirmed"] is True
    rig.mgr.wait(sid, 30)
    if sim is not None:
        assert sim.commands[-1] == "emergency_stop" and sim.params == START_PARAMS
    else:
        got = rig.wire()[n0:]
        stop = ("stop", {"emergency": True, "reason": "clinician emergency stop"})
        assert stop in got
        at = got.index(stop)
        # Before it, at most parameter sets that were in flight (sent before the press, still in
        # the proxy when the count was taken); after it, no parameter set at all.
        assert all(t == "param_set" for t, _ in got[:at]) and at <= 2
        assert all(t != "param_set" for t, _ in got[at + 1 :])
    _latch_holds(rig, sid, sim)
    _release(rig, sid)
    if sim is not None:
        assert sim.commands[-2:] == ["release_emergency_stop", "stop"] and not sim.is_latched()
    else:
        types = [t for t, _ in rig.wire()]
        assert types[-2:] == ["reset_to_safe", "stop"]
        assert rig.wire()[-1][1]["emergency"] is False
        assert rig.emu is not None and not rig.emu.walker.snapshot()["latched"]


def test_device_faults_become_events_and_a_fatal_one_latches(rig: Rig) -> None:
    sid = rig.session()
    rig.running(sid)
    sim = rig.sim(sid) if rig.kind == "sim" else None
    inject = sim.inject_fault if sim is not None else rig.emu.inject_fault  # type: ignore[union-attr]
    inject("OVERTEMP", "motor driver at 71 C", False)
    until(lambda: "device_fault" in rig.kinds(sid), what="device_fault event")
    assert rig.store.get_session(sid)["state"] == "running"  # non-fatal: tuning goes on
    inject("MOTOR", "motor phase open", True)
    until(lambda: rig.store.get_session(sid)["state"] == "estopped", what="estopped")
    rig.mgr.wait(sid, 30)
    s = rig.mgr.get(sid)
    assert s["reason"] == "plant fault" and s["safety"]["latched"]
    msgs = [e["message"] for e in rig.store.list_events(sid) if e["kind"] == "device_fault"]
    assert any("OVERTEMP" in m for m in msgs)
    if sim is not None:
        assert sim.commands[-1] == "emergency_stop"
    else:
        assert ("stop", {"emergency": True, "reason": "kneetune: plant fault"}) in rig.wire()
        assert any("MOTOR" in m for m in msgs)
    _latch_holds(rig, sid, sim)
    _release(rig, sid)


def test_the_knees_own_estop_leaves_the_session_estopped(rig: Rig) -> None:
    sid = rig.session()
    rig.running(sid)
    sim = rig.sim(sid) if rig.kind == "sim" else None
    if sim is not None:
        sim.emergency_stop("stop button on the knee")  # the knee's own button
    else:
        assert rig.emu is not None
        rig.emu.press_estop()
    until(lambda: rig.store.get_session(sid)["state"] == "estopped", what="estopped")
    rig.mgr.wait(sid, 30)
    s = rig.mgr.get(sid)
    assert s["reason"] == "device emergency stop" and s["safety"]["latched"]
    if sim is None:
        assert "ESTOP" in " ".join(
            e["message"] for e in rig.store.list_events(sid) if e["kind"] == "device_fault"
        )
    _latch_holds(rig, sid, sim)
    _release(rig, sid)


def test_estop_while_the_link_is_down_is_resent_first_on_reconnection(tmp_path: Path) -> None:
    """Device only: a simulated plant in process has no link to lose."""
    rig = Rig(tmp_path, "device")
    try:
        assert rig.proxy is not None and rig.emu is not None
        sid = rig.session()
        rig.running(sid)
        rig.proxy.set(blackhole=True)
        until(lambda: rig.store.get_session(sid)["reason"] == "link lost", what="link lost")
        n0 = len(rig.wire())
        out = rig.mgr.estop(sid, "clin")
        assert out["state"] == "estopped" and out["estop"]["confirmed"] is False
        assert out["reason"] == "emergency stop (not yet confirmed)"
        assert not out["safety"]["confirmed"] and out["safety"]["link"] == "lost"
        assert "NOT YET CONFIRMED" in rig.store.list_events(sid)[-1]["message"]
        assert len(rig.wire()) == n0  # nothing got through
        rig.proxy.set()
        until(lambda: "estop_confirmed" in rig.kinds(sid), what="estop_confirmed")
        first = rig.wire()[n0]
        assert first == ("stop", {"emergency": True, "reason": "clinician emergency stop"})
        assert rig.mgr.get(sid)["safety"]["confirmed"] is True
        _latch_holds(rig, sid, None)  # reconnection did not clear it
        _release(rig, sid)
    finally:
        rig.close()


def test_failure_cleanup_is_a_plain_stop(rig: Rig) -> None:
    sid = rig.session(max_updates=1)  # one update cannot succeed: the session fails
    s = rig.mgr.wait(sid, 60)
    assert s["state"] == "failed" and s["reason"] == "max updates reached"
    assert not s["safety"]["latched"] and s["knee_params"] == START_PARAMS.to_mapping()
    if rig.kind == "sim":
        ev = [e for e in rig.store.list_events(sid) if e["kind"] == "failed"][-1]
        assert ev["details"]["knee_params"] == START_PARAMS.to_mapping()
    else:
        assert rig.emu is not None
        types = [t for t, _ in rig.wire()]
        assert types[-1] == "stop" and rig.wire()[-1][1]["emergency"] is False
        assert "reset_to_safe" not in types
        snap = rig.emu.walker.snapshot()
        assert snap["state"] == "stopped" and not snap["latched"]
