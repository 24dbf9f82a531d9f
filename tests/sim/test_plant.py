"""SimPlant: conformance, determinism, bounds refusal, flags."""

from __future__ import annotations

import numpy as np
import pytest

from plant.conformance import check_plant
from plant.types import ImpedanceParams, OutOfBoundsError, PlantError, PlantFaultError
from sim.params import DEFAULT_BOUNDS, NEAR_TARGET_PARAMS, START_PARAMS
from sim.plant import SimPlant


def test_sim_plant_conforms() -> None:
    check_plant(lambda: SimPlant("default", seed=3))


def test_same_seed_and_params_give_bit_identical_cycles() -> None:
    runs = []
    for _ in range(2):
        p = SimPlant("default", seed=11)
        p.apply(NEAR_TARGET_PARAMS)
        runs.append(p.walk(3))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a.knee_angle_deg, b.knee_angle_deg)
        assert np.array_equal(a.load_n, b.load_n)
        assert np.array_equal(a.phase, b.phase)
        assert a.duration_s == b.duration_s


def test_different_seeds_differ_but_stay_close() -> None:
    """Seeds vary the strides, not the patient: the same gait within a few degrees."""
    from tuner.features import resample_cycle

    a = SimPlant("default", seed=1).walk(2)[-1]
    b = SimPlant("default", seed=2).walk(2)[-1]
    assert a.ok and b.ok
    assert not np.array_equal(a.knee_angle_deg[:50], b.knee_angle_deg[:50])
    gap_deg = np.abs(resample_cycle(a.knee_angle_deg) - resample_cycle(b.knee_angle_deg))
    assert gap_deg.max() < 5.0 < 0.1 * np.ptp(a.knee_angle_deg)  # vs a range of about 65 deg
    assert abs(a.duration_s - b.duration_s) < 0.05 * a.duration_s


def test_out_of_bounds_is_refused_and_not_applied() -> None:
    p = SimPlant("default")
    a = START_PARAMS.to_array()
    a[2, 0] = 5.0  # SWF stiffness far above its bound
    with pytest.raises(OutOfBoundsError, match=r"SWF\.k_nm_per_deg=5 outside"):
        p.apply(ImpedanceParams.from_array(a))
    assert p.params == START_PARAMS


def test_bounds_contain_start_and_near_target_sets() -> None:
    assert DEFAULT_BOUNDS.violations(START_PARAMS) == []
    assert DEFAULT_BOUNDS.violations(NEAR_TARGET_PARAMS) == []


def test_poses_are_recorded_on_request() -> None:
    p = SimPlant("light_short", record_poses=True)
    c = p.walk(1)[0]
    assert c.poses is not None
    assert c.poses.shape[1:] == (len(p.body_names), 7)
    assert 25 <= c.poses.shape[0] / c.duration_s <= 33  # about 30 Hz
    assert {g["body"] for g in p.geometry()} >= {"pelvis", "p_shank"}


def test_bad_mode_and_stop() -> None:
    with pytest.raises(PlantError, match="unknown mode"):
        SimPlant("default", mode="stairs")
    p = SimPlant("default")
    p.stop()
    with pytest.raises(PlantError, match="stopped"):
        p.walk(1)


def test_repeated_falls_raise_a_plant_fault() -> None:
    p = SimPlant("default")
    p._walker.set_impedance(np.tile([5.0, 90.0, 0.0], (4, 1)))  # bypass the bounds on purpose
    with pytest.raises(PlantFaultError, match="fell 5 times in a row"):
        p.walk(20)


def test_pace_must_be_positive() -> None:
    with pytest.raises(PlantError, match="pace"):
        SimPlant("default", pace=0.0)


def test_stop_from_another_thread_cuts_a_paced_walk_short() -> None:
    import threading

    p = SimPlant("default", pace=1.0)  # real time: 40 cycles would take about 50 s
    p.apply(NEAR_TARGET_PARAMS)  # not the safe set, so the reset below is seen
    assert p.params != p.describe().safe_params
    threading.Timer(0.3, p.reset_to_safe).start()
    threading.Timer(0.6, p.stop).start()
    cycles = p.walk(40)
    assert len(cycles) < 40
    assert p.params == p.describe().safe_params == START_PARAMS


def test_fsm_thresholds_are_configuration() -> None:
    from sim.fsm import FSMConfig

    late = SimPlant("default", fsm_config=FSMConfig(heel_strike_bw=0.6))
    early = SimPlant("default")
    a, b = late.walk(2)[-1], early.walk(2)[-1]
    assert a.load_n[0] > 0.6 * a.body_weight_n > b.load_n[0]  # STF starts at a higher load
