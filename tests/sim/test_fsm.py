"""Phase detection on synthetic signals."""

from __future__ import annotations

import numpy as np

from sim.fsm import STE, STF, SWE, SWF, FSMConfig, PhaseDetector

BW = 700.0


def _synthetic_cycle(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Knee angle (deg), velocity (deg/s) and load (N) of an idealised 1 s cycle."""
    z = t % 1.0
    ang = 5 + 12 * np.exp(-(((z - 0.13) / 0.06) ** 2)) + 58 * np.exp(-(((z - 0.72) / 0.12) ** 2))
    vel = np.gradient(ang, t)
    load = np.where(z < 0.6, BW * np.clip(np.minimum(z, 0.6 - z) / 0.05, 0, 1), 0.0)
    return ang, vel, load


def test_phases_follow_the_gait_events() -> None:
    t = np.arange(0, 3.0, 0.005)
    ang, vel, load = _synthetic_cycle(t)
    fsm = PhaseDetector(BW, FSMConfig())
    ph = np.array([fsm.update(ti, a, v, f) for ti, a, v, f in zip(t, ang, vel, load, strict=True)])
    z = t % 1.0
    second = (t >= 1.0) & (t < 2.0)
    # heel strike (load rises past 15 % BW at z = 0.0075) starts STF
    assert np.all(ph[second & (z > 0.02) & (z < 0.12)] == STF)
    assert np.all(ph[second & (z > 0.16) & (z < 0.5)] == STE)  # after the flexion peak
    assert np.all(ph[second & (z > 0.6) & (z < 0.71)] == SWF)  # unloaded, flexing
    assert np.all(ph[second & (z > 0.74) & (z < 0.99)] == SWE)  # past the swing peak
    starts = np.flatnonzero((ph[1:] == STF) & (ph[:-1] != STF)) + 1
    assert len(starts) == 3 and np.allclose(np.diff(t[starts[1:]]), 1.0, atol=0.006)


def test_timeouts_force_progress_and_flag_missing_heel_strike() -> None:
    fsm = PhaseDetector(BW, FSMConfig(stf_max_s=0.2, swe_max_s=0.3))
    fsm.reset(0.0, phase=SWE)
    fsm.update(0.1, 5.0, 0.0, BW)  # heel strike
    assert fsm.phase == STF
    for k in range(60):  # knee keeps flexing: no velocity sign change
        fsm.update(0.1 + 0.005 * k, 5.0 + k, 100.0, BW)
    assert fsm.phase == STE and fsm.forced == 1
    fsm.reset(0.0, phase=SWE)
    for k in range(100):  # never loaded
        fsm.update(0.005 * k, 5.0, 0.0, 0.0)
    assert fsm.timed_out


def test_stance_is_never_left_on_a_timeout() -> None:
    """Standing still: stance held for 30 s, flagged once per timeout. Full weight under the
    sim's defaults; 0.3 BW (partial weight bearing) under a device's hysteresis (the OSL
    agent's 0.2 BW in, 0.1 BW out)."""
    device = FSMConfig(heel_strike_bw=0.2, ste_to_swf_bw=0.1)
    for load_n, cfg in ((BW, FSMConfig()), (BW, device), (0.3 * BW, device)):
        fsm = PhaseDetector(BW, cfg)
        phases = {fsm.update(0.005 * k, 3.0, 0.0, load_n) for k in range(6000)}
        assert phases == {SWE, STF, STE} and fsm.phase == STE
        assert fsm.forced == 2  # STF timed out into STE, STE held past ste_max_s: both flagged
    # with hysteresis, a load hovering between the two thresholds does not flip stance/swing
    fsm = PhaseDetector(BW, device)
    loads = [0.25 * BW] * 40 + [0.15 * BW, 0.19 * BW, 0.11 * BW] * 200
    seen = [fsm.update(0.005 * k, 3.0, 0.0, f) for k, f in enumerate(loads)]
    assert seen[-1] == STE and SWF not in seen
    fsm.update(0.005 * len(loads), 3.0, 0.0, 0.09 * BW)  # below the toe-off threshold
    assert fsm.phase == SWF


def test_minimum_times_reject_chatter() -> None:
    fsm = PhaseDetector(BW, FSMConfig())
    fsm.reset(0.0, phase=SWE)
    fsm.update(0.01, 5.0, 0.0, BW)  # before swe_min_s: no heel strike yet
    assert fsm.phase == SWE
    fsm.update(0.06, 5.0, 0.0, BW)
    assert fsm.phase == STF
    fsm.update(0.07, 6.0, -5.0, BW)  # extension too early: still STF
    assert fsm.phase == STF
    fsm.update(0.12, 6.0, -5.0, BW)
    assert fsm.phase == STE
    fsm.update(0.2, 6.0, 0.0, 0.0)  # unloaded but < 0.25 s since heel strike
    assert fsm.phase == STE
    fsm.update(0.4, 6.0, 50.0, 0.0)
    assert fsm.phase == SWF
