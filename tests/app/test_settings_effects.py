"""Honest settings: each session setting changes what a session does (KNEETUNE_MAX_UPDATES,
KNEETUNE_CYCLES_PER_UPDATE, KNEETUNE_SAFETY_BOUND_DEG, KNEETUNE_SIM_PACE). They are the
defaults of a SessionSpec that leaves them out; the safety bound can only be tightened."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.bus import Bus
from app.errors import ConflictError
from app.session.manager import SessionManager
from app.session.plants import make_plant
from app.session.specs import SessionSpec
from app.settings import Settings
from app.storage.store import Store
from tests.fakes import START, FakePlant


class Rig:
    def __init__(self, tmp: Path, script: dict[Any, Any] | None = None, **settings: Any) -> None:
        self.store = Store(tmp / "k.db")
        self.plants: list[FakePlant] = []
        self.specs: list[Any] = []
        self.mgr = SessionManager(
            self.store, Bus(), Settings(link_poll_s=0.02, **settings), self._make
        )
        self.pid = self.store.create_patient({"name": "Settings"})["id"]
        self.script = script

    def _make(self, spec: Any, *_: Any) -> FakePlant:
        self.specs.append(spec)
        self.plants.append(FakePlant(seed=0, script=self.script))
        return self.plants[-1]

    def run(self, **spec: Any) -> dict[str, Any]:
        s = self.mgr.create(
            {"patient_id": self.pid, "initial_params": START.to_mapping(), **spec}, "t"
        )
        self.mgr.start(s["id"], "t")
        return self.mgr.wait(s["id"], 60)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Any]:
    made: list[Rig] = []

    def make(**kw: Any) -> Rig:
        made.append(Rig(tmp_path / str(len(made)), **kw))
        return made[-1]

    yield make
    for r in made:
        r.mgr.shutdown()
        r.store.close()


def test_max_updates_setting_limits_a_session_that_gives_none(rig: Any) -> None:
    r = rig(max_updates=3)
    s = r.run()
    assert s["spec"]["max_updates"] == 3
    assert s["state"] in ("failed", "succeeded") and s["update_index"] <= 3
    assert s["state"] == "succeeded" or s["reason"] == "max updates reached"
    assert rig(max_updates=3).run(max_updates=5)["spec"]["max_updates"] == 5  # spec wins


def test_cycles_per_update_setting_sets_the_cycles_walked_per_update(rig: Any) -> None:
    r = rig(cycles_per_update=2)
    s = r.run(max_updates=3)
    assert s["spec"]["cycles_per_update"] == 2
    per_update: dict[int, int] = {}
    for c in r.store.list_cycles(s["id"]):
        per_update[c["update_index"]] = per_update.get(c["update_index"], 0) + 1
    assert per_update and set(per_update.values()) == {2}


def test_safety_bound_setting_is_the_default_and_the_limit(rig: Any) -> None:
    offset = {2: {"peak_offset_deg": {"STE": 9.0}}}  # STE about 7 deg off at update 2
    r = rig(script=offset, safety_bound_deg=7.0)
    s = r.run(max_updates=3)
    assert s["spec"]["safety_bound_deg"] == 7.0
    kinds = [e["kind"] for e in r.store.list_events(s["id"])]
    assert "safety_reset" in kinds  # beyond 7 deg (but inside the usual 12)
    r12 = rig(script=offset)
    s12 = r12.run(max_updates=3)
    assert "safety_reset" not in [e["kind"] for e in r12.store.list_events(s12["id"])]
    with pytest.raises(ConflictError, match="only be tightened"):
        r.mgr.create({"patient_id": r.pid, "safety_bound_deg": 12.0}, "t")
    tight = r.mgr.create({"patient_id": r.pid, "safety_bound_deg": 3.0}, "t")
    assert tight["spec"]["safety_bound_deg"] == 3.0


def test_sim_pace_setting_paces_a_sim_plant_whose_spec_gives_none(tmp_path: Path) -> None:
    store = Store(tmp_path / "k.db")
    try:
        mgr = SessionManager(store, Bus(), Settings(sim_pace=3.0))
        pid = store.create_patient({"name": "Pace"})["id"]
        s = mgr.create({"patient_id": pid, "plant": {"kind": "sim"}}, "t")
        assert s["spec"]["plant"]["pace"] == 3.0
        plant = make_plant(SessionSpec.model_validate(s["spec"]).plant)
        assert getattr(plant, "pace", None) == 3.0
        fast = mgr.create({"patient_id": pid, "plant": {"kind": "sim", "pace": None}}, "t")
        assert fast["spec"]["plant"]["pace"] is None  # explicit null: as fast as possible
        assert mgr.create({"patient_id": pid}, "t")["spec"]["plant"]["pace"] == 3.0
    finally:
        store.close()
