"""The shared Plant conformance check: every Plant implementation runs check_plant().

Usage in a test module:

    def test_my_plant_conforms() -> None:
        check_plant(lambda: MyPlant(...))

It checks the contract of plant.protocol.Plant and docs/dev/architecture.md: describe() is well
formed; out-of-bounds parameters are refused with OutOfBoundsError naming the field (and nothing is
applied); walk(n) returns n well-formed GaitCycles; reset_to_safe() applies
describe().safe_params; emergency_stop() latches (apply and walk refuse with
EmergencyStopLatchedError, reset_to_safe does not clear it) until release_emergency_stop();
stop() is idempotent. The members with a default (plant.protocol) are checked too: holds()
reports what was applied (when the plant reports it), is_linked() and take_faults() answer
in their types, latch_epoch() counts every emergency stop and release_latch() refuses the
latch of an older count, hold() keeps the set it was given (when the plant can keep one),
and close() is idempotent.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from plant.protocol import Plant
from plant.types import (
    CYCLE_FLAGS,
    PARAM_NAMES,
    PHASES,
    EmergencyStopLatchedError,
    GaitCycle,
    ImpedanceParams,
    OutOfBoundsError,
    PlantDescription,
)


def check_description(d: PlantDescription) -> None:
    """describe() carries bounds containing the safe set, a sample rate and units."""
    assert isinstance(d, PlantDescription)
    lo, hi = d.bounds.arrays()
    assert lo.shape == hi.shape == (4, 3)
    assert np.all(lo <= hi), "every lower bound must be <= its upper bound"
    assert d.bounds.violations(d.safe_params) == [], "safe_params must lie inside the bounds"
    assert d.sample_rate_hz > 0
    for key in PARAM_NAMES:
        assert key in d.units


def check_cycle(c: GaitCycle, sample_rate_hz: float) -> None:
    """One GaitCycle is well formed (lengths, monotone time, labels, flags, finite values)."""
    assert isinstance(c, GaitCycle)
    n = c.n_samples
    assert n >= 2
    for arr in (c.knee_angle_deg, c.knee_velocity_deg_s, c.load_n, c.phase):
        assert arr.shape == (n,)
    assert c.phase.dtype == np.int8
    assert set(np.unique(c.phase)) <= set(range(len(PHASES)))
    dt = np.diff(c.t_s)
    assert np.all(dt > 0), "t_s must be strictly increasing"
    assert np.allclose(np.median(dt), 1.0 / sample_rate_hz, rtol=0.05)
    assert c.duration_s > 0
    assert c.flags <= set(CYCLE_FLAGS), f"unknown flags {set(c.flags) - set(CYCLE_FLAGS)}"
    for arr in (c.t_s, c.knee_angle_deg, c.knee_velocity_deg_s, c.load_n):
        assert np.all(np.isfinite(arr))
    if c.poses is not None:
        assert c.poses.ndim == 3 and c.poses.shape[2] == 7


def _outside(d: PlantDescription, phase: int, param: int, above: bool) -> ImpedanceParams:
    lo, hi = d.bounds.arrays()
    a = d.safe_params.to_array()
    span = max(hi[phase, param] - lo[phase, param], 1.0)
    a[phase, param] = hi[phase, param] + 0.1 * span if above else lo[phase, param] - 0.1 * span
    return ImpedanceParams.from_array(a)


def check_plant(make_plant: Callable[[], Plant], n_cycles: int = 3) -> None:
    """Run a fresh plant from make_plant() through the Plant contract."""
    plant = make_plant()
    assert isinstance(plant, Plant)
    d = plant.describe()
    check_description(d)

    assert plant.is_linked() is True, "a plant just built is linked"
    assert plant.device_id is None or isinstance(plant.device_id, str)
    current = plant.holds()
    for phase, param, above in ((0, 0, True), (2, 1, False), (3, 2, True)):
        bad = _outside(d, phase, param, above)
        try:
            plant.apply(bad)
        except OutOfBoundsError as err:
            assert f"{PHASES[phase]}.{PARAM_NAMES[param]}" in str(err), str(err)
        else:
            raise AssertionError(f"{PHASES[phase]}: an out-of-bounds set was accepted")
        if current is not None:
            assert plant.holds() == current, "a refused parameter set must not be applied"

    lo, hi = d.bounds.arrays()
    inside = ImpedanceParams.from_array(0.9 * d.safe_params.to_array() + 0.1 * (lo + hi) / 2)
    plant.apply(inside)
    if current is not None:
        assert plant.holds() == inside
    assert plant.walk(0) == []
    cycles = plant.walk(n_cycles)
    assert len(cycles) == n_cycles
    for c in cycles:
        check_cycle(c, d.sample_rate_hz)
    idx = [c.index for c in cycles]
    assert idx == sorted(idx) and len(set(idx)) == len(idx), "cycle indices must increase"
    assert cycles[0].t_s[0] < cycles[-1].t_s[0]

    plant.reset_to_safe()
    if current is not None:
        assert plant.holds() == d.safe_params
    after = plant.walk(1)
    assert len(after) == 1 and after[0].index > cycles[-1].index

    check_latch(plant, inside)
    again = plant.walk(1)
    assert len(again) == 1 and again[0].index > after[-1].index
    check_faults(plant)

    held = plant.hold(inside)
    if held is not None:
        assert held == inside, "hold() keeps the set it was given"
        assert plant.holds() in (None, inside)
    plant.stop()
    plant.stop()
    plant.close()
    plant.close()


def check_faults(plant: Plant) -> None:
    """take_faults() is a list of {code, detail, fatal} records."""
    for fault in plant.take_faults():
        assert {"code", "detail", "fatal"} <= set(fault), f"a fault record lacks a key: {fault}"


def check_latch(plant: Plant, params: ImpedanceParams) -> None:
    """emergency_stop() latches on the safe set until release_emergency_stop(), and nothing
    else (apply, walk, reset_to_safe) gets through or clears it."""
    d = plant.describe()
    assert not plant.is_latched()
    before = plant.latch_epoch()
    assert plant.emergency_stop("conformance check") is True, "a linked plant confirms at once"
    assert plant.is_latched()
    epoch = plant.latch_epoch()
    assert plant.emergency_stop("conformance check") is True, "emergency_stop is idempotent"
    if before is not None:
        assert epoch == before + 1, "latch_epoch() counts every emergency stop"
        try:
            plant.release_latch(epoch)  # a second stop came after this count
        except EmergencyStopLatchedError:
            pass
        else:
            raise AssertionError("release_latch() released the latch of an older count")
        assert plant.is_latched(), "a refused release keeps the latch"
    for attempt in (lambda: plant.apply(params), lambda: plant.walk(1)):
        try:
            attempt()
        except EmergencyStopLatchedError:
            pass
        else:
            raise AssertionError("a latched plant accepted apply() or walk()")
    plant.reset_to_safe()
    assert plant.is_latched(), "reset_to_safe() must not clear the latch"
    if plant.holds() is not None:
        assert plant.holds() == d.safe_params
    plant.release_emergency_stop()
    assert not plant.is_latched()
