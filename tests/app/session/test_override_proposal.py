"""An override made while a proposal waits (approve mode) replaces the proposal at once: the
clinician's parameters go to the knee without an approve, and the proposal is gone."""

from __future__ import annotations

from collections.abc import Callable

from plant.types import ImpedanceParams, PhaseParams
from tests.app.conftest import Harness
from tests.fakes import START
from tests.waiting import wait_for


def _until(pred: Callable[[], bool], what: str, timeout_s: float = 20.0) -> None:
    wait_for(pred, timeout_s, what=what)


def test_override_while_a_proposal_waits_replaces_it(harness: Callable[..., Harness]) -> None:
    h = harness(delay_s=0.01)
    s = h.manager.create(h.spec(approve_mode=True, max_updates=50), "tester")
    sid = s["id"]
    h.manager.start(sid, "tester")
    _until(lambda: h.manager.get(sid)["proposed"] is not None, "a waiting proposal")
    k = h.manager.get(sid)["update_index"]
    mine = START.replace_phase("STF", PhaseParams(4.5, 12.0, 0.05))
    h.manager.override(sid, mine, "clin")
    plant = h.plants[0]
    _until(lambda: plant.params == mine, "the override at the knee")
    _until(lambda: h.manager.get(sid)["state"] == "running" and not h.manager.get(sid)["reason"],
           "running again")  # fmt: skip
    events = h.store.list_events(sid)
    ov = [e for e in events if e["kind"] == "override"][-1]
    assert ov["update_index"] == k  # at once: no approve, no further update needed
    assert "replaces the proposal" in ov["message"]
    assert ImpedanceParams.from_mapping(ov["details"]["params"]) == mine
    assert "approved" not in [e["kind"] for e in events]
    row = next(u for u in h.store.list_updates(sid) if u["update_index"] == k)
    assert ImpedanceParams.from_mapping(row["params"]) == mine  # in force after update k
    h.manager.stop(sid, "tester")
