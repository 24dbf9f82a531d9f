"""The 4-phase FSM on the replayed gait: transitions from load, knee angle and velocity."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from osl_agent.config import FsmConfig, HardwareConfig
from osl_agent.gait_fsm import STE, STF, SWE, SWF, GaitFsm, Sample
from osl_agent.knee import GaitRecording, ReplayKnee
from osl_agent.units import angle_deg, load_n_from_fz, velocity_deg_s


def _run(gait: GaitRecording, cfg: FsmConfig, n: int) -> tuple[np.ndarray, list[int], GaitFsm, int]:
    """Phases the FSM gives the replayed readings (through the SDK-unit path), heel-strike
    ticks, the FSM, and the most timeouts counted in any cycle."""
    knee = ReplayKnee(HardwareConfig(), 200.0, gait)
    fsm = GaitFsm(gait.body_weight_n, cfg)
    phases, strikes = [], []
    forced = 0
    for i in range(n):
        r = knee.read()
        s = Sample(i / 200.0, angle_deg(r.knee_angle_rad), velocity_deg_s(r.knee_velocity_rad_s),
                   load_n_from_fz(r.fz_n))  # fmt: skip
        phases.append(fsm.update(s))
        if fsm.heel_strike:
            strikes.append(i)
        forced = max(forced, fsm.forced)
    return np.array(phases), strikes, fsm, forced


def test_phases_follow_the_recorded_gait(gait: GaitRecording) -> None:
    n = len(gait.t_s)
    phases, strikes, _, forced = _run(gait, FsmConfig(), 2 * n)  # twice round the loop
    assert forced == 0  # no timeout in any cycle
    # the recording starts at a heel strike; the FSM starts in SWE and sees it at sample 10
    # (swe_min_s), then one heel strike per recorded cycle, twice
    rec_strikes = np.flatnonzero((gait.phase == STF) & (np.roll(gait.phase, 1) == SWE))
    assert strikes[0] == 10 and len(strikes) == 2 * len(rec_strikes)
    assert [s - n for s in strikes[len(rec_strikes) :]] == list(rec_strikes)
    settled = phases[n:]  # second pass: the FSM is in step
    agree = float(np.mean(settled == gait.phase))
    print(f"phase agreement with the walker's own FSM labels: {agree:.4f}")
    assert agree > 0.99
    # every cycle visits STF, STE, SWF, SWE in that order
    for a, b in itertools.pairwise(strikes[1:]):
        seq = [int(p) for i, p in enumerate(phases[a:b]) if i == 0 or p != phases[a + i - 1]]
        assert seq == [STF, STE, SWF, SWE]


def test_thresholds_are_configurable(gait: GaitRecording) -> None:
    n = len(gait.t_s)
    base, _, _, _ = _run(gait, FsmConfig(), 2 * n)
    # a later toe-off threshold (less load) moves STE -> SWF later in every cycle
    late, _, _, _ = _run(gait, dataclasses.replace(FsmConfig(), ste_to_swf_bw=0.01), 2 * n)
    assert np.sum(late == STE) > np.sum(base == STE)
    assert np.sum(late == SWF) < np.sum(base == SWF)
    # a swing angle above the swing peak (~68 deg): SWF ends only by its timeout (forced)
    cfg = dataclasses.replace(FsmConfig(), swf_min_angle_deg=80.0)
    forced, _, _, _ = _run(gait, cfg, 2 * n)
    runs = _run_lengths(forced, SWF)
    assert max(_run_lengths(base, SWF)) < 100
    limit = int(cfg.swf_max_s * 200)  # 0.6 s of samples, then forced (+1 for float rounding)
    assert runs[1:-1] and set(runs[1:-1]) <= {limit, limit + 1}


def _run_lengths(phases: np.ndarray, phase: int) -> list[int]:
    out, k = [], 0
    for p in phases:
        if p == phase:
            k += 1
        elif k:
            out.append(k)
            k = 0
    return out


def test_no_load_no_heel_strike(gait: GaitRecording) -> None:
    """Standing on nothing (load 0): the knee never leaves SWE, so no cycle starts."""
    fsm = GaitFsm(gait.body_weight_n, FsmConfig())
    for i in range(400):
        fsm.update(Sample(i / 200.0, 5.0, 0.0, 0.0))
        assert not fsm.heel_strike
    assert fsm.phase == SWE and fsm.timed_out
