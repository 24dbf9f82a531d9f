"""Costs, scaling and the stopping/safety rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tuner.costs import (
    CostWeights,
    PhaseScaling,
    action_to_delta,
    default_scaling,
    delta_to_action,
    normalised_state,
    stage_cost,
    tolerance_edge_cost,
)
from tuner.rules import (
    TargetSet,
    back_to_best,
    early_stop,
    in_target,
    is_success,
    reset_set_unsafe,
    safety_violation,
)


def test_early_stop_threshold_is_cost_at_tolerance_edge() -> None:
    edge = tolerance_edge_cost(1.5, 0.03)
    assert edge == pytest.approx(0.1875**2 + 0.5 * 0.125**2)
    assert round(edge, 3) == 0.043
    x = normalised_state(1.5, 0.03, default_scaling("STF"))
    assert stage_cost(x, np.zeros(3)) == pytest.approx(edge)


def test_scaling_defaults() -> None:
    assert default_scaling("SWF").action == (0.05, 1.0, 0.0005)
    for p in ("STF", "STE", "SWE"):
        assert default_scaling(p) == PhaseScaling(8.0, 0.24, (0.05, 0.5, 0.0005))
    np.testing.assert_allclose(action_to_delta([1, -1, 0.5]), [0.05, -0.5, 0.00025])
    np.testing.assert_allclose(delta_to_action(action_to_delta([0.2, 0.3, -0.4])), [0.2, 0.3, -0.4])
    with pytest.raises(ValueError, match="phase"):
        default_scaling("XYZ")
    with pytest.raises(ValueError, match="positive"):
        PhaseScaling(action=(0.05, 0.0, 0.1))


def test_stage_cost_weights() -> None:
    w = CostWeights()
    np.testing.assert_array_equal(w.rs, np.diag([1.0, 0.5]))
    np.testing.assert_array_equal(w.ra, 0.01 * np.eye(3))
    assert stage_cost([1.0, 2.0], [1.0, 0.0, 1.0], w) == pytest.approx(1 + 2 + 0.02)
    with pytest.raises(ValueError, match="positive semidefinite"):
        CostWeights(rs=-np.eye(2))
    with pytest.raises(ValueError, match="match"):
        stage_cost([1.0], [0, 0, 0])


def test_target_success_and_safety() -> None:
    assert in_target(1.5, -0.03) and not in_target(1.51, 0.0) and not in_target(0, 0.031)
    assert in_target(2.0, 0.0, TargetSet(peak_deg=2.0))
    assert not is_success([True] * 9)
    assert is_success([False, False] + [True] * 8)
    assert not is_success([False] * 3 + [True] * 7)
    assert is_success([False] * 50 + [True, True, False, True, True, True, False, True, True, True])
    assert safety_violation(12.01) and safety_violation(-13) and not safety_violation(12.0)
    assert safety_violation(float("nan"))


def test_early_stop_on_synthetic_series() -> None:
    rng = np.random.default_rng(0)
    k = np.arange(15)
    falling = 0.5 - 0.02 * k + rng.normal(0, 0.01, 15)
    es = early_stop(falling.tolist())
    assert es.stop and es.reason == "slope" and es.ci_high is not None and es.ci_high < 0
    # The same series with a safety reset: the slope rule does not apply.
    assert not early_stop(falling.tolist(), had_reset=True).stop
    flat_high = 0.3 + rng.normal(0, 0.01, 15)
    assert not early_stop(flat_high.tolist()).stop
    low = 0.02 + rng.normal(0, 0.002, 15)
    es = early_stop(low.tolist())
    assert es.stop and es.reason in ("cost", "slope") and es.mean_cost < 0.043
    rising_low = 0.01 + 0.001 * k
    assert early_stop(rising_low.tolist()).reason == "cost"
    noisy_fall = 0.5 - 0.001 * k + 0.3 * np.where(k % 2 == 0, 1.0, -1.0)
    assert not early_stop(noisy_fall.tolist()).stop
    with pytest.raises(ValueError, match="NaN"):
        early_stop([0.1, float("nan"), 0.2])


@given(st.lists(st.floats(0, 10), min_size=3, max_size=40))
@settings(max_examples=50, deadline=None)
def test_early_stop_slope_matches_scipy(costs: list[float]) -> None:
    from scipy import stats

    es = early_stop(costs)
    lr = stats.linregress(np.arange(len(costs)), costs)
    assert es.slope == pytest.approx(lr.slope, abs=1e-9)
    assert es.mean_cost == pytest.approx(float(np.mean(costs)))


def test_reset_set_unsafe_counts_resets_in_the_window() -> None:
    assert not reset_set_unsafe([3, 5], 5)  # two resets: not yet
    assert reset_set_unsafe([3, 5, 7], 7)  # three within 10 updates
    assert not reset_set_unsafe([1, 5, 11], 11)  # update 1 has left the window (2..11)
    assert reset_set_unsafe([2, 5, 11], 11)
    assert reset_set_unsafe([4], 4, need=1, window=1)
    with pytest.raises(ValueError, match="need=0"):
        reset_set_unsafe([1], 1, need=0)


def test_back_to_best_after_a_drift() -> None:
    bad = [1.0] * 10
    assert back_to_best(bad, 0.4, since_updates=20)  # median 1.0 > 2 x 0.4
    assert not back_to_best(bad, 0.4, since_updates=19)  # the best set is too recent
    assert not back_to_best(bad, 0.5, since_updates=30)  # not more than twice as bad
    assert not back_to_best(bad[:9], 0.1, since_updates=30)  # fewer than 10 updates
    assert back_to_best([0.1] * 4 + [float("inf")] * 6, 0.1, since_updates=25)  # resets
    assert not back_to_best(bad, float("inf"), since_updates=30)
    assert back_to_best(bad, 0.0, since_updates=30)
    with pytest.raises(ValueError, match=r"ratio=1\.0"):
        back_to_best(bad, 0.1, since_updates=30, ratio=1.0)
