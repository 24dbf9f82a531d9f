"""How the knee answers its parameters: signs, authority, a reachable target, variability."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from plant.types import ImpedanceParams
from sim.normative import TARGET_PEAK_DEG, TARGET_PEAK_FRAC
from sim.params import NEAR_TARGET_PARAMS, START_PARAMS
from sim.patients import get_patient
from sim.peaks import cycle_peaks, mean_peaks
from sim.plant import SimPlant
from sim.sensitivity import sensitivity


def _peaks(
    params: ImpedanceParams, n: int = 8, seed: int = 0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    p = SimPlant("default", seed=seed)
    p.apply(params)
    p.walk(2)
    return mean_peaks(p.walk(n))


def _with(params: ImpedanceParams, phase: int, param: int, value: float) -> ImpedanceParams:
    a = params.to_array()
    a[phase, param] = value
    return ImpedanceParams.from_array(a)


@pytest.mark.parametrize(
    ("phase", "param", "lo", "hi"),
    [
        (0, 1, 10.0, 16.0),  # raising STF theta_e raises the stance flexion peak
        (1, 1, 10.0, 16.0),  # raising STE theta_e raises the stance extension minimum
        (2, 1, 50.0, 57.0),  # raising SWF theta_e raises the swing flexion peak
        (2, 0, 0.28, 0.42),  # a stiffer SWF spring pulls harder toward theta_e: higher peak
        (3, 1, 10.0, 15.0),  # raising SWE theta_e raises the swing extension minimum
    ],
)
def test_sensitivity_signs(phase: int, param: int, lo: float, hi: float) -> None:
    a_lo, _ = _peaks(_with(NEAR_TARGET_PARAMS, phase, param, lo))
    a_hi, _ = _peaks(_with(NEAR_TARGET_PARAMS, phase, param, hi))
    assert a_hi[phase] > a_lo[phase] + 1.0


def test_near_target_set_solves_the_problem_and_start_set_does_not() -> None:
    a, t = _peaks(NEAR_TARGET_PARAMS, n=12)
    assert np.all(np.abs(a - TARGET_PEAK_DEG) < 1.0), a - TARGET_PEAK_DEG
    assert np.all(np.abs(t - TARGET_PEAK_FRAC) < 0.02), t - TARGET_PEAK_FRAC
    a, t = _peaks(START_PARAMS, n=12)
    err = np.abs(a - TARGET_PEAK_DEG)
    assert np.sum(err > 2.5) >= 3 and np.all(err < 10.0), err  # several degrees, yet safe
    assert np.all(np.abs(t - TARGET_PEAK_FRAC) < 0.03)  # timing already normal


def test_four_cycle_averages_vary_little_but_not_zero() -> None:
    p = SimPlant("default", seed=4)
    p.apply(NEAR_TARGET_PARAMS)
    cycles = p.walk(40)
    a = np.array([cycle_peaks(c)[0] for c in cycles]).reshape(10, 4, 4).mean(axis=1)
    sd = a.std(axis=0)
    assert np.all(sd < 0.5), sd
    assert np.all(sd > 0.0), sd


@pytest.mark.slow
def test_every_phase_has_authority_and_coupling_is_weaker() -> None:
    s = sensitivity(get_patient("default"), NEAR_TARGET_PARAMS, n_cycles=8)
    assert np.all(s.authority_deg() >= 1.0), s.authority_deg()
    for p in range(4):  # a phase's parameters move its own peak most
        own = s.authority_deg()[p]
        other = np.nanmax(np.abs(np.r_[s.minus[3 * p : 3 * p + 3], s.plus[3 * p : 3 * p + 3]]))
        assert other == pytest.approx(own)
