"""A graceful shutdown leaves running sessions interrupted; resume continues them."""

from __future__ import annotations

from collections.abc import Callable

from app.bus import Bus
from app.session.manager import SessionManager
from tests.app.conftest import Harness
from tests.fakes import FakePlant
from tests.waiting import wait_for


def test_shutdown_interrupts_and_resume_continues(harness: Callable[..., Harness]) -> None:
    h = harness(delay_s=0.01)
    s = h.manager.create(h.spec(max_updates=25), "tester")
    h.manager.start(s["id"], "tester")
    wait_for(lambda: h.store.get_session(s["id"])["update_index"] >= 5, 30, what="update 5")
    h.manager.shutdown()
    row = h.store.get_session(s["id"])
    assert row["state"] == "interrupted" and row["reason"] == "server shutdown"
    k = row["update_index"]
    mgr = SessionManager(h.store, Bus(), plant_factory=lambda *a: FakePlant(seed=1))
    mgr.resume(s["id"], "tester")
    end = mgr.wait(s["id"], 30)
    assert end["update_index"] == 25 > k
    assert len(h.store.list_samples(s["id"])) == 24 * 4
    mgr.shutdown()


def test_live_owner_keeps_its_sessions(harness: Callable[..., Harness]) -> None:
    import os
    import socket

    h = harness()
    s = h.manager.create(h.spec(), "tester")
    with h.store.transaction() as db:  # as if another live process were running it
        h.store.set_session(
            db, s["id"], state="running", owner_pid=os.getppid(), owner_host=socket.gethostname()
        )
    SessionManager(h.store, Bus())
    assert h.store.get_session(s["id"])["state"] == "running"
    with h.store.transaction() as db:  # that process is gone now
        h.store.set_session(db, s["id"], owner_pid=2**22 + 12345)
    SessionManager(h.store, Bus())
    assert h.store.get_session(s["id"])["state"] == "interrupted"


def test_a_resumed_session_runs_the_tuning_variant_it_ran_before(
    harness: Callable[..., Harness],
) -> None:
    """The variant is kept with the engine snapshot (app.session.variant): a session the
    research harness created with one resumes with it, not with the product's."""
    from benchmarks.research.variants import VARIANTS

    h = harness(delay_s=0.01)
    s = h.manager.create(h.spec(max_updates=12), "tester", VARIANTS["whole_cycle"])
    h.manager.start(s["id"], "tester")
    wait_for(lambda: h.store.get_session(s["id"])["update_index"] >= 3, 30, what="update 3")
    h.manager.shutdown()
    k = h.store.get_session(s["id"])["update_index"]
    mgr = SessionManager(h.store, Bus(), plant_factory=lambda *a: FakePlant(seed=1))
    mgr.resume(s["id"], "tester")
    end = mgr.wait(s["id"], 30)
    mgr.shutdown()
    assert end["update_index"] == 12 > k
    snap = h.store.get_session(s["id"], with_engine=True)["engine"]
    assert snap is not None and snap["variant"]["timing"] == "cycle"  # written after the resume
    assert snap["variant"]["name"] == "whole_cycle"
