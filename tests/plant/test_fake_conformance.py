"""The test double honours the same Plant contract as every real plant."""

from __future__ import annotations

from plant.conformance import check_plant
from tests.fakes import FakePlant


def test_fake_plant_conforms() -> None:
    check_plant(lambda: FakePlant(seed=0))
