"""Property tests: emergency stop, release, start, resume, override and approve sent in many
interleavings to sessions on a real device link (DeviceLinkPlant -> DeviceEmulator), and
what the knee ends with. A confirmed e-stop is never undone by a release already in flight;
a release names the latch it was shown (an older one is refused with ConflictError); nothing
but the latched stop reaches a latched knee; one knee has one controller."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.errors import ConflictError, KneetuneError
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store
from plant.types import ImpedanceParams
from tests.fakes import IDEAL, START, FakePlant
from tests.waiting import wait_for

KEY = "race-pairing-key-0123"
ACTIONS = ("release", "estop", "start", "resume", "override", "approve")


@dataclass
class Rig:
    emu: DeviceEmulator
    store: Store
    mgr: SessionManager
    pid: str
    done: list[tuple[str, float, float, str]] = field(default_factory=list)
    # (action, start s, end s, outcome "ok" | error class name), perf_counter clock

    def spec(self, **kw: Any) -> dict[str, Any]:
        device = {"kind": "device", "address": self.emu.address, "pairing_key": KEY}
        return {"patient_id": self.pid, "max_updates": 500, "plant": device,
                "initial_params": START.to_mapping(), **kw}  # fmt: skip

    def knee_latched(self) -> bool:
        return bool(self.emu.walker.snapshot()["latched"])


@pytest.fixture
def rig_factory(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[], Rig]]:
    made: list[Rig] = []

    def make() -> Rig:
        emu = DeviceEmulator(FakePlant(seed=5, delay_s=0.01), KEY).start()
        store = Store(tmp_path_factory.mktemp("race") / "k.db")
        mgr = SessionManager(store, Bus(history=500), Settings(link_poll_s=0.02))
        rig = Rig(emu, store, mgr, store.create_patient({"name": "Race"})["id"])
        made.append(rig)
        return rig

    yield make
    for r in made:
        r.mgr.shutdown()
        r.store.close()
        r.emu.close()


def _running(rig: Rig, **spec: Any) -> str:
    sid = rig.mgr.create(rig.spec(**spec), "clin")["id"]
    rig.mgr.start(sid, "clin")
    wait_for(lambda: rig.store.get_session(sid)["update_index"] >= 1, 30, what="update 1")
    return sid


def _latch_shown(rig: Rig, sid: str) -> tuple[ImpedanceParams, str]:
    safety = rig.mgr.get(sid)["safety"]
    assert safety["latched"] and isinstance(safety["latch"], str)
    assert safety["release_params"] is not None
    return ImpedanceParams.from_mapping(safety["release_params"]), safety["latch"]


def _act(rig: Rig, name: str, sid: str, shown: tuple[ImpedanceParams, str]) -> None:
    t0 = time.perf_counter()
    outcome = "ok"
    try:
        if name == "release":
            rig.mgr.release_estop(sid, shown[0], shown[1], "clin")
        elif name == "estop":
            if not rig.mgr.estop(sid, "clin")["estop"]["confirmed"]:
                outcome = "unconfirmed"
        elif name == "start":
            rig.mgr.start(sid, "clin")
        elif name == "resume":
            rig.mgr.resume(sid, "clin")
        elif name == "override":
            rig.mgr.override(sid, IDEAL, "clin")
        else:
            rig.mgr.approve(sid, "clin")
    except KneetuneError as e:
        outcome = type(e).__name__
    rig.done.append((name, t0, time.perf_counter(), outcome))


def _run_together(rig: Rig, sid: str, plan: list[tuple[str, float]], shown: Any) -> None:
    """Each action in its own thread, started after its delay (s), all from one barrier."""
    barrier = threading.Barrier(len(plan))

    def go(name: str, delay_s: float) -> None:
        barrier.wait()
        end = time.perf_counter() + delay_s
        while time.perf_counter() < end:  # a busy wait: offsets of a few ms
            pass
        _act(rig, name, sid, shown)

    threads = [threading.Thread(target=go, args=a) for a in plan]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not any(t.is_alive() for t in threads)


def _expect_latched(done: list[tuple[str, float, float, str]]) -> bool:
    """The last clinician action in time wins: the knee ends unlatched only when a release
    succeeded and started after the last e-stop had answered."""
    last_estop_end = max((end for name, _, end, _ in done if name == "estop"), default=-1.0)
    return not any(
        name == "release" and out == "ok" and start > last_estop_end for name, start, _, out in done
    )


def _nothing_but_the_stop_while_latched(emu: DeviceEmulator) -> None:
    """From an emergency stop to the next release the device received no parameter set."""
    latched = False
    for type_, fields in emu.log.received:
        if type_ == "stop" and fields.get("emergency"):
            latched = True
        elif type_ == "reset_to_safe":
            latched = False
        assert not (latched and type_ == "param_set"), emu.log.received


plans = st.lists(
    st.tuples(st.sampled_from(ACTIONS), st.floats(0.0, 0.02)), min_size=1, max_size=5
).map(lambda p: [("release", 0.0), ("estop", 0.0), *p])


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(plan=plans)
def test_stop_and_release_in_any_interleaving_leave_the_knee_as_the_last_action_says(
    rig_factory: Callable[[], Rig], plan: list[tuple[str, float]]
) -> None:
    rig = rig_factory()
    sid = _running(rig)
    assert rig.mgr.estop(sid, "clin")["estop"]["confirmed"]
    rig.mgr.wait(sid, 30)
    shown = _latch_shown(rig, sid)
    _run_together(rig, sid, plan, shown)
    assert all(out != "unconfirmed" for name, _, _, out in rig.done if name == "estop")
    # true answers: on a latched session nothing else succeeds (nothing was applied)
    assert all(out != "ok" for name, _, _, out in rig.done if name not in ("estop", "release"))
    expect = _expect_latched(rig.done)
    assert rig.knee_latched() == expect, rig.done
    s = rig.mgr.get(sid)
    assert s["safety"]["latched"] == expect and s["state"] == "estopped", (s, rig.done)
    if expect:  # the latch now in force can be released, and only by its own id
        assert s["safety"]["latch"] != shown[1] or not any(n == "estop" for n, *_ in rig.done[1:])
        params, latch = _latch_shown(rig, sid)
        rig.mgr.release_estop(sid, params, latch, "clin")
        assert not rig.knee_latched()
    _nothing_but_the_stop_while_latched(rig.emu)


def test_a_release_for_an_older_latch_is_refused_and_the_knee_stays_latched(
    rig_factory: Callable[[], Rig],
) -> None:
    rig = rig_factory()
    sid = _running(rig)
    rig.mgr.estop(sid, "clin")
    rig.mgr.wait(sid, 30)
    params, first = _latch_shown(rig, sid)
    assert rig.mgr.estop(sid, "clin")["estop"]["confirmed"]  # a second stop: a new latch
    _, second = _latch_shown(rig, sid)
    assert second != first
    with pytest.raises(ConflictError) as e:
        rig.mgr.release_estop(sid, params, first, "clin")
    assert e.value.field == "latch"
    assert rig.knee_latched() and rig.mgr.get(sid)["safety"]["latched"]
    rig.mgr.release_estop(sid, params, second, "clin")
    assert not rig.knee_latched() and rig.mgr.get(sid)["safety"]["latch"] is None
    wait_for(lambda: not rig.emu.has_client, 10, what="the released session's link closed")


@settings(max_examples=8, deadline=None, suppress_health_check=list(HealthCheck))
@given(delay_s=st.floats(0.0, 0.05), estop_first=st.booleans())
def test_an_estop_racing_start_sends_nothing_but_the_stop(
    rig_factory: Callable[[], Rig], delay_s: float, estop_first: bool
) -> None:
    rig = rig_factory()
    sid = rig.mgr.create(rig.spec(), "clin")["id"]
    plan = [("estop", 0.0 if estop_first else delay_s), ("start", delay_s if estop_first else 0.0)]
    _run_together(rig, sid, plan, None)
    wait_for(lambda: rig.mgr.get(sid)["state"] == "estopped", 30, what="estopped")
    rig.mgr.wait(sid, 30)
    assert rig.knee_latched(), rig.done
    _nothing_but_the_stop_while_latched(rig.emu)


def test_one_knee_has_one_controller(rig_factory: Callable[[], Rig]) -> None:
    """A second session on the knee's address is refused (409) while the first runs, and
    while it is latched; once the first ended and was released, a new one may start."""
    rig = rig_factory()
    first = _running(rig)
    second = rig.mgr.create(rig.spec(), "clin")["id"]
    with pytest.raises(ConflictError) as e:
        rig.mgr.start(second, "clin")
    assert first in str(e.value) and e.value.field == "plant"
    assert rig.mgr.get(second)["state"] == "created"
    rig.mgr.estop(first, "clin")
    rig.mgr.wait(first, 30)
    with pytest.raises(ConflictError):
        rig.mgr.start(second, "clin")
    params, latch = _latch_shown(rig, first)
    rig.mgr.release_estop(first, params, latch, "clin")
    rig.mgr.start(second, "clin")
    wait_for(lambda: rig.store.get_session(second)["update_index"] >= 1, 30, what="update 1")
    assert rig.mgr.stop(second, "clin")["state"] == "stopped"
    wait_for(lambda: not rig.emu.has_client, 10, what="the stopped session's link closed")


def test_a_release_made_before_a_later_estop_is_never_sent(rig_factory: Callable[[], Rig]) -> None:
    """The plant-level serialisation, deterministic: a release made for the e-stop count read
    before another e-stop is refused by the link (nothing sent) and the knee stays latched."""
    from app.device.plant import DeviceLinkPlant
    from plant.types import EmergencyStopLatchedError
    from sim.plant import SimPlant

    rig = rig_factory()
    plant = DeviceLinkPlant(rig.emu.address, KEY)
    try:
        assert plant.emergency_stop("first")
        epoch = plant.latch_epoch()
        assert plant.emergency_stop("second, after the release was made")
        with pytest.raises(EmergencyStopLatchedError):
            plant.release_latch(epoch)
        assert rig.knee_latched() and plant.is_latched()
        assert not any(t == "reset_to_safe" for t, _ in rig.emu.log.received)
        plant.release_latch(plant.latch_epoch())
        assert not rig.knee_latched()
    finally:
        plant.close()
    sim = SimPlant("default", seed=1)
    sim.emergency_stop()
    epoch = sim.latch_epoch()
    sim.emergency_stop()
    with pytest.raises(EmergencyStopLatchedError):
        sim.release_latch(epoch)
    assert sim.is_latched()


class _RefusesFirstEstop(DeviceEmulator):
    """The emulator with one fault: it answers its first emergency stop with `error`
    (ref_n = that frame's n) instead of acting on it."""

    refused = 0

    def _receive(self, conn: Any, frame: bytes) -> None:
        from app.device.protocol import unseal

        msg = unseal(conn.key, frame)
        if msg["type"] == "stop" and msg.get("emergency") and not self.refused:
            self.refused += 1
            conn.counter.check(msg["n"])
            conn.post("error", {"code": "INTERNAL", "detail": "busy", "ref_n": msg["n"]}, True)
            return
        super()._receive(conn, frame)


def test_an_estop_the_device_refused_is_sent_again_under_a_fresh_n_with_an_alarm() -> None:
    from app.device.plant import DeviceLinkPlant

    emu = _RefusesFirstEstop(FakePlant(seed=5, delay_s=0.01), KEY).start()
    plant = DeviceLinkPlant(emu.address, KEY)
    try:
        plant.emergency_stop("clinician emergency stop")
        wait_for(lambda: bool(emu.walker.snapshot()["latched"]), 10, what="the knee latched")
        assert emu.refused == 1 and plant.stats()["estops_refused"] == 1
        wait_for(plant.is_latched, 5, what="the latch confirmed")
        faults = plant.take_faults()
        assert [f["code"] for f in faults] == ["ESTOP_REFUSED"], faults
    finally:
        plant.close()
        emu.close()


def test_a_refused_release_closes_the_link_it_opened(rig_factory: Callable[[], Rig]) -> None:
    """The knee holds its own latch (estop_latch): once confirmed, the session keeps no link.
    A release refused for stale parameters or an older latch opens one and closes it again;
    no client reconnects afterwards."""
    from app.errors import InvalidInputError

    rig = rig_factory()
    sid = _running(rig)
    rig.mgr.estop(sid, "clin")
    rig.mgr.wait(sid, 30)
    wait_for(lambda: not rig.emu.has_client, 10, what="the latched session's link closed")
    params, latch = _latch_shown(rig, sid)
    stale = ImpedanceParams.from_mapping(IDEAL.to_mapping())
    connections = rig.emu.log.connections
    with pytest.raises(InvalidInputError):
        rig.mgr.release_estop(sid, stale, latch, "clin")
    assert rig.emu.log.connections == connections + 1  # the release connected once
    wait_for(lambda: not rig.emu.has_client, 10, what="the refused release's link closed")
    with pytest.raises(ConflictError):  # refused before anything is opened
        rig.mgr.release_estop(sid, params, "an-older-latch", "clin")
    assert rig.emu.log.connections == connections + 1 and rig.knee_latched()
    rig.mgr.release_estop(sid, params, latch, "clin")
    wait_for(lambda: not rig.emu.has_client, 10, what="the release's link closed")
    assert rig.mgr.plant_of(sid) is None  # nothing kept that could reconnect
