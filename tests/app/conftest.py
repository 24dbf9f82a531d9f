"""Builders for the app tests: a Store on a temporary file, a manager over fake plants."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from app.bus import Bus
from app.session.manager import SessionManager
from app.session.variant import PRODUCT, TuningVariant
from app.settings import Settings
from app.storage.store import Store
from tests.fakes import START, FakePlant


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    s = Store(tmp_path / "k.db")
    yield s
    s.close()


class Harness:
    """A SessionManager whose plants are FakePlants (kept in .plants by session seed)."""

    def __init__(self, store: Store, **fake: Any) -> None:
        self.store, self.bus = store, Bus(history=5000, retired_history=5000)
        self.fake = fake
        self.plants: list[FakePlant] = []
        self.manager = SessionManager(
            store, self.bus, Settings(link_poll_s=0.02), plant_factory=self._make
        )
        self.patient = store.create_patient({"name": "Test Patient", "side": "right"})

    def _make(self, spec: Any, patient: Any, mode: str, seed: int, sid: str) -> FakePlant:
        p = FakePlant(seed=seed, **self.fake)
        self.plants.append(p)
        return p

    def spec(self, **kw: Any) -> dict[str, Any]:
        return {"patient_id": self.patient["id"], "initial_params": START.to_mapping(), **kw}

    def run(self, variant: TuningVariant = PRODUCT, **kw: Any) -> dict[str, Any]:
        """Create (with variant: app.session.variant), start and wait for one session."""
        s = self.manager.create(self.spec(**kw), "tester", variant)
        self.manager.start(s["id"], "tester")
        return self.manager.wait(s["id"], 120)


@pytest.fixture
def harness(store: Store) -> Iterator[Callable[..., Harness]]:
    made: list[Harness] = []

    def make(**fake: Any) -> Harness:
        h = Harness(store, **fake)
        made.append(h)
        return h

    yield make
    for h in made:
        h.manager.shutdown()
