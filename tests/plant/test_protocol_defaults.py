"""A plant that implements only the eight methods without a default gets the documented
defaults of the others (plant.protocol.Plant) and passes the conformance check."""

from __future__ import annotations

from plant.conformance import check_plant
from plant.protocol import Plant, hold
from plant.types import GaitCycle, ImpedanceParams, PlantDescription
from tests.fakes import IDEAL, FakePlant


class EightMethods(Plant):
    """The eight methods of a FakePlant, nothing more."""

    def __init__(self) -> None:
        self.inner = FakePlant(seed=4)

    def describe(self) -> PlantDescription:
        return self.inner.describe()

    def apply(self, params: ImpedanceParams) -> None:
        self.inner.apply(params)

    def walk(self, n_cycles: int) -> list[GaitCycle]:
        return self.inner.walk(n_cycles)

    def reset_to_safe(self) -> None:
        self.inner.reset_to_safe()

    def stop(self) -> None:
        self.inner.stop()

    def emergency_stop(self, reason: str = "emergency stop") -> bool:
        return self.inner.emergency_stop(reason)

    def release_emergency_stop(self) -> None:
        self.inner.release_emergency_stop()

    def is_latched(self) -> bool:
        return self.inner.is_latched()


def test_the_defaults_are_the_documented_ones() -> None:
    p = EightMethods()
    assert isinstance(p, Plant)
    assert p.is_linked() is True
    assert p.take_faults() == []
    assert p.holds() is None and p.latch_epoch() is None and p.device_id is None
    assert p.store_everyday(IDEAL) is None
    assert p.hold(IDEAL) is None and p.inner.stops == 0, "the default hold does nothing"
    p.emergency_stop("test")
    p.release_latch(None)  # the default: a plain release_emergency_stop()
    assert not p.is_latched() and p.inner.releases == 1
    p.close()
    p.close()


def test_a_plant_that_cannot_hold_a_set_is_stopped_on_its_safe_set() -> None:
    p = EightMethods()
    p.apply(IDEAL)
    assert hold(p, IDEAL) == p.describe().safe_params
    assert p.inner.stops == 1 and p.inner.params == p.describe().safe_params


def test_a_plant_with_only_the_eight_methods_conforms() -> None:
    check_plant(EightMethods)
