"""The transfemoral sound side (Patient.sound_side): its timing follows the walked cycle, the
default sound side walks bit for bit as before (docs/dev/sim.md "The sound side")."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from benchmarks.sound_side import reference_knee_times_frac
from plant.types import GaitCycle
from sim.params import NEAR_TARGET_PARAMS, START_PARAMS
from sim.patients import PatientError, get_patient, with_changes
from sim.plant import SimPlant
from sim.reference import (
    REFERENCE_STANCE_FRAC,
    TABLE_SIZE,
    build_reference,
    stance_warp,
    warp_reference,
)
from sim.walker import Walker
from tuner.symmetry import sound_cycles, stance_fractions

PINNED_DEFAULT_WALK = "10b40bbd92aa52c833902bd06706b8f238cc72f64a751286e04afd5b79297066"
"""sha256 of the default and 'slow' (ramp up) presets' 6 cycles at the start set, seed 3,
taken before the sound side existed: the default sound side must not move one bit."""

STANCE_TIMING_TOL_FRAC = 0.025
"""Tolerance of the sound knee's stance extrema (STF, STE) against its warped reference, as a
fraction of the walked sound cycle (docs/dev/sim.md "The sound side")."""
SWING_TIMING_TOL_FRAC = 0.10
"""Tolerance of its swing extrema (SWF, SWE): they come 5-10 % of the cycle early, because the
clock still holds terminal swing until the sound foot lands (docs/dev/sim.md)."""
CYCLE_TOL = 0.10
"""The walked sound cycle lies within 10 % of the patient's nominal period (4-8 % short; the
reference sound side walks 10-17 % long)."""


def test_default_sound_side_walks_bit_for_bit_as_before() -> None:
    h = hashlib.sha256()
    for preset, mode in (("default", "level"), ("slow", "ramp_up")):
        plant = SimPlant(preset, mode=mode, seed=3)
        plant.apply(START_PARAMS)
        for c in plant.walk(6):
            assert c.sound_knee_angle_deg is None and c.sound_load_n is None
            for a in (c.t_s, c.knee_angle_deg, c.knee_velocity_deg_s, c.load_n, c.phase):
                h.update(np.ascontiguousarray(a).tobytes())
            h.update(repr((c.duration_s, sorted(c.flags))).encode())
    assert h.hexdigest() == PINNED_DEFAULT_WALK


def test_sound_side_is_validated_naming_the_field() -> None:
    with pytest.raises(PatientError, match=r"Patient\.sound_side='prosthetic'.*'transfemoral'"):
        with_changes(get_patient("default"), sound_side="prosthetic")
    assert get_patient("transfemoral_sound").sound_side == "transfemoral"


def _walk(patient_name: str, n: int = 24) -> tuple[Walker, list[GaitCycle]]:
    """The patient with a transfemoral sound side at the near-target set (a tuned knee)."""
    w = Walker(with_changes(get_patient(patient_name), sound_side="transfemoral"), seed=0)
    w.set_impedance(NEAR_TARGET_PARAMS.to_array())
    return w, w.run(n, discard=6)


@pytest.mark.parametrize("name", ["default", "heavy_tall", "gen0_0", "gen0_2"])
def test_transfemoral_sound_stance_is_longer_and_its_timing_follows_the_cycle(name: str) -> None:
    w, cycles = _walk(name)
    assert all(c.sound_knee_angle_deg is not None for c in cycles)
    assert all(c.sound_knee_angle_deg.shape == c.t_s.shape for c in cycles)  # type: ignore[union-attr]
    ok = [c for c in cycles if c.ok]
    assert len(ok) == len(cycles)
    sound = sound_cycles(
        [c.t_s for c in ok],
        [c.sound_knee_angle_deg for c in ok],
        [c.sound_load_n for c in ok],
        w.bw_n,
    )
    assert len(sound) >= len(ok) - 2  # one sound cycle per prosthetic cycle
    prosthetic = stance_fractions([c.t_s for c in ok], [c.load_n for c in ok], w.bw_n)
    sound_stance = float(np.median([c.stance_frac for c in sound]))
    assert sound_stance > float(np.median(prosthetic)) + 0.01, (sound_stance, prosthetic)
    expected = reference_knee_times_frac(w.patient, w.cfg)
    err = np.median([c.features().peak_time_frac - expected for c in sound], axis=0)
    assert np.all(np.abs(err[:2]) <= STANCE_TIMING_TOL_FRAC), err
    assert np.all(np.abs(err[2:]) <= SWING_TIMING_TOL_FRAC), err
    walked_s = float(np.median([c.duration_s for c in sound]))
    assert abs(walked_s / w.patient.period_s - 1.0) <= CYCLE_TOL


def test_the_stance_warp_moves_the_reference_toe_off_and_keeps_the_curve() -> None:
    u, du = stance_warp(0.65)
    s = np.arange(TABLE_SIZE) / TABLE_SIZE
    assert np.all(np.diff(u) > 0) and u[0] == 0.0 and u[-1] < 1.0
    assert np.interp(0.65, s, u) == pytest.approx(REFERENCE_STANCE_FRAC, abs=1e-3)
    assert np.all(du > 0)
    ref = build_reference()
    warped = warp_reference(ref, 0.65)
    assert warped.knee.max() == pytest.approx(ref.knee.max(), abs=1e-3)  # same curve, retimed
    # the swing flexion peak moves from 72 % to 65 + (72 - 60) * 35 / 40 = 75.5 % of the cycle
    assert s[np.argmax(ref.knee)] == pytest.approx(0.72, abs=0.01)
    assert s[np.argmax(warped.knee)] == pytest.approx(0.755, abs=0.01)
    assert warp_reference(ref, REFERENCE_STANCE_FRAC).knee == pytest.approx(ref.knee)
    with pytest.raises(ValueError, match=r"stance_frac=0\.9"):
        stance_warp(0.9)
