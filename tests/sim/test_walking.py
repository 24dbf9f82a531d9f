"""Every preset walks; ramps walk; falls are flagged, never hidden."""

from __future__ import annotations

import numpy as np
import pytest

from plant.types import ImpedanceParams
from sim.params import DEFAULT_BOUNDS, START_PARAMS
from sim.patients import PRESETS
from sim.plant import SimPlant
from sim.walker import Walker


@pytest.mark.slow
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_each_preset_walks_300_cycles_at_the_start_set(preset: str) -> None:
    plant = SimPlant(preset, seed=7)
    plant.apply(START_PARAMS)
    cycles = plant.walk(300)
    assert plant.falls == 0
    assert all(c.ok for c in cycles), [sorted(c.flags) for c in cycles if not c.ok][:5]
    d = np.array([c.duration_s for c in cycles])
    assert d.std() < 0.05 * d.mean()  # regular gait, not a stumble


@pytest.mark.slow
@pytest.mark.parametrize(
    ("mode", "preset"), [(m, p) for m in ("ramp_up", "ramp_down") for p in sorted(PRESETS)]
)
def test_presets_walk_ramps(mode: str, preset: str) -> None:
    plant = SimPlant(preset, mode=mode, seed=1)
    cycles = plant.walk(40)
    assert plant.falls == 0 and all(c.ok for c in cycles)


def test_default_patient_walks_ramps_quickly() -> None:
    for mode in ("ramp_up", "ramp_down"):
        plant = SimPlant("default", mode=mode, seed=2)
        cycles = plant.walk(10)
        assert plant.falls == 0 and all(c.ok for c in cycles)


@pytest.mark.slow
def test_random_sets_inside_the_bounds_walk() -> None:
    """No falls anywhere in the box; irregular strides (flagged) stay rare (docs/dev/sim.md)."""
    lo, hi = DEFAULT_BOUNDS.arrays()
    rng = np.random.default_rng(2)
    irregular_sets, flagged = 0, 0
    for k in range(12):
        plant = SimPlant("default", seed=k)
        plant.apply(ImpedanceParams.from_array(rng.uniform(lo, hi)))
        cycles = plant.walk(10)
        assert plant.falls == 0, k
        bad = sum(not c.ok for c in cycles)
        irregular_sets += bad > 0
        flagged += bad
    assert irregular_sets <= 1 and flagged <= 6


def test_a_fall_is_flagged_and_the_walker_restarts() -> None:
    w = Walker(PRESETS["default"], seed=0)
    w.set_impedance(np.tile([5.0, 90.0, 0.0], (4, 1)))  # a knee that drives into flexion
    cycles = w.run(4)
    assert w.falls >= 1
    fallen = [c for c in cycles if "fall" in c.flags]
    assert fallen and all("incomplete" in c.flags for c in fallen)
    assert not any(c.ok for c in fallen)
