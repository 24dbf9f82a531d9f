"""The out-of-reach diagnosis (tuner.reach) on synthetic linear plants whose reachable set is
known in closed form: it names the blocked feature, its nearest achievable value and the
cause, and it stays silent where the target can be met, even when no sample reached it."""

from __future__ import annotations

import numpy as np

from tuner.reach import MIN_COVER, MIN_SAMPLES, diagnose
from tuner.rules import TargetSet

LO, HI = np.zeros(12), np.ones(12)  # parameters already in [0, 1]
TOL = (TargetSet(),) * 4
TARGET_PEAK = np.array([20.0, 5.0, 60.0, 3.0])
TARGET_TIME = np.array([0.15, 0.40, 0.72, 0.97])


def _samples(
    n: int, c_swe: np.ndarray, seed: int = 0, other_time_err: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n updates; every phase's peak on target (noise 0.05 deg), the other phases' timing
    off by other_time_err; SWE's C (parameter 11) is c_swe, the rest random in [0.3, 0.7]."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.3, 0.7, (n, 12))
    p[:, 11] = c_swe
    peaks = TARGET_PEAK + rng.normal(0.0, 0.05, (n, 4))
    times = TARGET_TIME + other_time_err + rng.normal(0.0, 0.0005, (n, 4))
    return p, peaks, times


def _run(p: np.ndarray, peaks: np.ndarray, times: np.ndarray):  # type: ignore[no-untyped-def]
    return diagnose(p, peaks, times, TARGET_PEAK, TARGET_TIME, TOL, LO, HI)


def test_a_timing_the_explored_box_cannot_reach_is_named_with_its_nearest_value() -> None:
    c = np.linspace(0.2, 0.8, 30)
    p, peaks, times = _samples(30, c)
    times[:, 3] = 0.90 + 0.03 * c + np.random.default_rng(1).normal(0.0, 0.0005, 30)
    d = _run(p, peaks, times)
    assert d is not None
    (b,) = d.blocked
    assert (b.phase, b.feature, b.direction) == ("SWE", "timing", "early")
    # the model's best at C's upper end of the explored box widened by 0.1 (0.9)
    assert abs(b.achievable - (0.90 + 0.03 * 0.9)) < 0.002
    assert d.cause == "impedance" and b.at_bound == () and not b.coupled
    assert b.target == TARGET_TIME[3] and b.tolerance == 0.03


def test_a_parameter_at_its_bound_is_named() -> None:
    c = np.linspace(0.2, 1.0, 30)
    p, peaks, times = _samples(30, c)
    times[:, 3] = 0.90 + 0.03 * c
    d = _run(p, peaks, times)
    assert d is not None and d.cause == "bounds" and d.blocked[0].at_bound == ("C",)
    assert abs(d.blocked[0].achievable - 0.93) < 0.002
    assert "C" in d.explanation


def test_every_phase_early_with_peaks_in_target_points_at_alignment() -> None:
    c = np.linspace(0.2, 0.8, 30)
    p, peaks, times = _samples(30, c, other_time_err=-0.02)
    times[:, 3] = 0.90 + 0.03 * c
    d = _run(p, peaks, times)
    assert d is not None and d.cause == "timing_shift"
    assert "prosthetist" in d.explanation and "early" in d.explanation


def test_never_in_tolerance_but_reachable_beyond_the_explored_range_is_not_diagnosed() -> None:
    # the samples stay 1-4 % outside the tolerance, but C's trend brings SWE in within
    # the widened explored box: no diagnosis (a false "out of reach" is a failure)
    c = np.linspace(0.2, 0.5, 30)
    p, peaks, times = _samples(30, c)
    times[:, 3] = 0.88 + 0.10 * c
    assert np.all(np.abs(times[:, 3] - TARGET_TIME[3]) > 0.03)
    assert _run(p, peaks, times) is None


def test_a_narrow_exploration_says_nothing() -> None:
    # out of reach over the whole range, but C was only walked over a fifth of it
    c = np.linspace(0.4, 0.4 + 0.2, 30)
    p, peaks, times = _samples(30, c)
    times[:, 3] = 0.90 + 0.03 * c
    assert _run(p, peaks, times) is None
    assert MIN_COVER > 0.2


def test_peak_and_timing_that_cannot_be_met_together_are_coupling() -> None:
    # SWE's C brings the timing in only where the peak leaves its tolerance
    c = np.linspace(0.0, 1.0, 40)
    p, peaks, times = _samples(40, c)
    times[:, 3] = 0.90 + 0.10 * c
    peaks[:, 3] = TARGET_PEAK[3] + 20.0 * (c - 0.3)
    d = _run(p, peaks, times)
    assert d is not None and d.cause == "coupling"
    assert [(b.phase, b.feature, b.coupled) for b in d.blocked] == [("SWE", "timing", True)]


def test_too_few_samples_or_a_sample_in_target_say_nothing() -> None:
    c = np.linspace(0.2, 0.8, MIN_SAMPLES - 1)
    p, peaks, times = _samples(MIN_SAMPLES - 1, c)
    times[:, 3] = 0.90
    assert _run(p, peaks, times) is None
    c = np.linspace(0.2, 0.8, 30)
    p, peaks, times = _samples(30, c)
    times[:, 3] = 0.90
    times[7, 3] = TARGET_TIME[3]  # one update was in the target set: reachable
    assert _run(p, peaks, times) is None


def _other_phase_plant(gain: float, n: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SWE's peak (deg) moves with its own C (parameter 11) and with SWF's C (parameter 8,
    gain deg per range fraction); the samples walk SWF's C over [0.40, 0.45] only, so the
    phase's own model sees SWF's moves as noise and no sample is in."""
    rng = np.random.default_rng(3)
    p = rng.uniform(0.2, 0.8, (n, 12))
    p[:, 8] = rng.uniform(0.40, 0.45, n)
    peaks = TARGET_PEAK + rng.normal(0.0, 0.05, (n, 4))
    peaks[:, 3] = TARGET_PEAK[3] + 5.0 + gain * (0.4 - p[:, 8]) - p[:, 11]
    times = TARGET_TIME + rng.normal(0.0, 0.0005, (n, 4))
    return p, peaks, times


def test_a_peak_with_a_way_in_through_another_phases_parameters_is_not_out_of_reach() -> None:
    # SWE's own parameters cannot bring its peak in, SWF's C can (past the samples, inside
    # the explored box widened by TRUST_WIDEN): the twelve-parameter model sees it
    p, peaks, times = _other_phase_plant(gain=30.0)
    assert np.all(peaks[:, 3] - TARGET_PEAK[3] > 1.5)
    assert _run(p, peaks, times) is None
    # the same samples where SWF's C does nothing for SWE: out of reach
    p, peaks, times = _other_phase_plant(gain=0.0)
    d = _run(p, peaks, times)
    assert d is not None and [(b.phase, b.feature) for b in d.blocked] == [("SWE", "peak")]
    assert d.blocked[0].direction == "high"


def _session(offset: float, gain: float, updates: int = 60) -> int | None:
    """A session walked update by update on a linear plant (every parameter drawn anew each
    update in [0.1, 0.9]; SWE's timing = target + offset + gain C_SWE): the update at which
    the same (phase, feature) has been out of reach three updates in a row (the session's
    report, app.session.reach), or None."""
    rng = np.random.default_rng(11)
    p = rng.uniform(0.1, 0.9, (updates, 12))
    peaks = TARGET_PEAK + rng.normal(0.0, 0.05, (updates, 4))
    times = TARGET_TIME + rng.normal(0.0, 0.0005, (updates, 4))
    times[:, 3] = TARGET_TIME[3] + offset + gain * p[:, 11] + rng.normal(0.0, 0.001, updates)
    streak: dict[tuple[str, str], int] = {}
    for k in range(1, updates + 1):
        d = _run(p[:k], peaks[:k], times[:k])
        keys = set() if d is None else {(b.phase, b.feature) for b in d.blocked}
        streak = {key: streak.get(key, 0) + 1 for key in keys}
        if streak and min(streak.values()) >= 3:
            return k
    return None


def test_a_box_that_cannot_reach_is_reported_within_40_updates_and_one_that_can_never() -> None:
    # out of reach: the best C leaves SWE's timing 5.2 % early (tolerance 3 %)
    at = _session(offset=-0.07, gain=0.02)
    assert at is not None and MIN_SAMPLES <= at <= 40
    # reachable: every sample 3.5-11.5 % early, but C's trend brings it to 2.5 % early at
    # C = 1, inside the explored box widened by TRUST_WIDEN: never reported in 60 updates
    assert _session(offset=-0.125, gain=0.1) is None
