"""The plausibility gate's rules, one by one, and its totality (it never raises)."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from plant.plausibility import MIN_SAMPLES, GateContext, check_cycle
from plant.types import GaitCycle
from tests.fakes import FakePlant


def _good() -> GaitCycle:
    return FakePlant(seed=4).walk(1)[0]


def test_a_normal_cycle_passes_and_the_sim_walker_meets_the_rules() -> None:
    assert check_cycle(_good()) == []
    from sim.patients import get_patient
    from sim.plant import SimPlant

    plant = SimPlant("default", seed=2)
    ctx = GateContext(period_s=get_patient("default").period_s)
    for c in plant.walk(6):
        assert check_cycle(c, ctx) == [], c.index
        ctx = GateContext(ctx.period_s, ctx.sample_rate_hz, float(c.t_s[-1]))


def _with(c: GaitCycle, **kw: object) -> GaitCycle:
    return dataclasses.replace(c, **kw)  # type: ignore[arg-type]


def test_the_cycles_of_issue_9_are_refused_with_their_reason() -> None:
    c = _good()
    three = _with(c, t_s=c.t_s[:3], knee_angle_deg=c.knee_angle_deg[:3],
                  knee_velocity_deg_s=c.knee_velocity_deg_s[:3], load_n=c.load_n[:3],
                  phase=c.phase[:3], duration_s=0.015)  # fmt: skip
    assert "fewer than" in check_cycle(three)[0]
    spike = c.knee_angle_deg.copy()
    spike[50] = 720.0
    assert any(
        "knee_angle_deg" in r and "720" in r for r in check_cycle(_with(c, knee_angle_deg=spike))
    )
    n = 12_000  # a 60 s "cycle"
    t = np.arange(n) / 200.0
    long = GaitCycle(0, t, np.full(n, 10.0), np.zeros(n), np.full(n, 700.0),
                     np.repeat(np.arange(4, dtype=np.int8), n // 4), 60.0)  # fmt: skip
    assert "more than" in check_cycle(long)[0]


def test_each_rule() -> None:
    c = _good()
    n = c.n_samples
    nan = c.knee_velocity_deg_s.copy()
    nan[7] = np.nan
    assert check_cycle(_with(c, knee_velocity_deg_s=nan)) == [
        "knee_velocity_deg_s holds NaN or inf"
    ]
    back = c.t_s.copy()
    back[10], back[11] = back[11], back[10]
    assert "t_s not strictly increasing" in check_cycle(_with(c, t_s=back))
    assert any("before the previous" in r
               for r in check_cycle(c, GateContext(prev_end_s=float(c.t_s[5]))))  # fmt: skip
    assert any("do not match duration" in r for r in check_cycle(_with(c, duration_s=3.0)))
    assert any("outside" in r for r in check_cycle(c, GateContext(period_s=0.3)))
    rev = c.phase[::-1].copy()
    assert any("not STF" in r or "backwards" in r for r in check_cycle(_with(c, phase=rev)))
    two = np.where(c.phase > 1, 1, c.phase).astype(np.int8)
    assert any("missing" in r for r in check_cycle(_with(c, phase=two)))
    bad_label = c.phase.copy()
    bad_label[3] = 9
    assert any("phase labels" in r for r in check_cycle(_with(c, phase=bad_label)))
    load = c.load_n.copy()
    load[0] = 1e7
    assert any("load_n" in r for r in check_cycle(_with(c, load_n=load)))
    ragged = _with(c, load_n=c.load_n[: n - 1])
    assert "different lengths" in check_cycle(ragged)[0]
    # a cycle the plant flagged (a fall) keeps the structural rules only
    fall = _with(c, flags=frozenset({"fall"}), phase=two)
    assert check_cycle(fall) == []


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300)
@given(
    n=st.integers(0, 3 * MIN_SAMPLES),
    data=st.data(),
    duration=floats,
    period=st.none() | floats,
    prev=st.none() | floats,
)
def test_the_gate_never_raises_and_refuses_garbage(
    n: int, data: st.DataObject, duration: float, period: float | None, prev: float | None
) -> None:
    arr = arrays(np.float64, n, elements=floats)
    c = GaitCycle(
        index=0,
        t_s=data.draw(arr),
        knee_angle_deg=data.draw(arr),
        knee_velocity_deg_s=data.draw(arr),
        load_n=data.draw(arr),
        phase=data.draw(arrays(np.int8, n)),
        duration_s=duration,
    )
    reasons = check_cycle(c, GateContext(period_s=period, prev_end_s=prev))
    assert isinstance(reasons, list) and all(isinstance(r, str) for r in reasons)
    if n < MIN_SAMPLES:
        assert reasons


def _shifted(c: GaitCycle, dt_s: float) -> GaitCycle:
    return _with(c, t_s=c.t_s + dt_s)


def test_a_forward_clock_jump_is_one_rejected_cycle_and_the_next_ones_pass() -> None:
    """A cycle whose clock jumped 1e6 s ahead is refused on its own (more plant time passed
    than the plant's pace allows); judged against the last plausible cycle, the correct ones
    after it pass, so one glitch costs one cycle."""
    from sim.plant import SimPlant

    cycles = SimPlant("default", seed=3).walk(4)
    t0 = float(cycles[0].t_s[0])
    ctx = GateContext(prev_end_s=float(cycles[0].t_s[-1]), anchor_s=t0, elapsed_s=1.2, pace=1.0)
    jumped = _shifted(cycles[1], 1e6)
    reasons = check_cycle(jumped, ctx)
    assert len(reasons) == 1 and "jumped forward" in reasons[0], reasons
    # the engine keeps the last plausible reference: the next correct cycle passes
    ctx_after = dataclasses.replace(ctx, elapsed_s=2.4)
    assert check_cycle(cycles[2], ctx_after) == []
    # a real pause (host time passed too) is no jump, nor a fast sim's stride (pace 50), nor
    # cycles the plant buffered and sends in a burst (judged from the anchor, not the last)
    paused = _shifted(cycles[1], 100.0)
    assert check_cycle(paused, dataclasses.replace(ctx, elapsed_s=32.0)) == []
    assert check_cycle(paused, dataclasses.replace(ctx, elapsed_s=0.4, pace=50.0)) == []
    assert check_cycle(paused, dataclasses.replace(ctx, elapsed_s=0.4)) != []
    # an unknown pace skips the rule
    assert check_cycle(jumped, dataclasses.replace(ctx, pace=None)) == []
