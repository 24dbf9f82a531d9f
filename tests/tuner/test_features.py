"""Feature extraction: normative curve (zero error), shifted/scaled copies, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.research.curves import reference_phase_labels
from benchmarks.research.whole_cycle import harmonic_series
from tuner.features import (
    FeatureError,
    average_time_features,
    extract_time_features,
    harmonic_coefficients,
    resample_cycle,
)
from tuner.normative import load_curve, target_time_features

CURVE = load_curve("adult_natural")
LABELS = reference_phase_labels(CURVE)
TARGET = target_time_features(CURVE)


def test_normative_curve_has_zero_error() -> None:
    f = extract_time_features(CURVE.mean_deg, LABELS)
    pe, te = f.errors(TARGET)
    np.testing.assert_allclose(pe, 0.0, atol=1e-12)
    np.testing.assert_allclose(te, 0.0, atol=1e-12)


def test_target_matches_provenance_facts() -> None:
    # PROVENANCE.md: 19.44 @ 12 %, 7.19 @ 39 %, 63.38 @ 72 %, 3.81 @ 97 % (sample grid).
    np.testing.assert_allclose(TARGET.peak_angle_deg, [19.44, 7.19, 63.38, 3.81], atol=0.05)
    np.testing.assert_allclose(TARGET.peak_time_frac, [0.12, 0.39, 0.72, 0.97], atol=0.006)


@given(shift=st.floats(-10, 10), scale=st.floats(0.5, 1.5))
@settings(max_examples=30, deadline=None)
def test_shift_and_scale_give_known_angle_error(shift: float, scale: float) -> None:
    f = extract_time_features(scale * CURVE.mean_deg + shift, LABELS)
    pe, te = f.errors(TARGET)
    np.testing.assert_allclose(pe, (scale - 1.0) * TARGET.peak_angle_deg + shift, atol=1e-9)
    np.testing.assert_allclose(te, 0.0, atol=1e-9)


def test_time_shift_gives_known_timing_error() -> None:
    # A smooth peak sampled densely and delayed by 0.013 of the cycle.
    z = np.linspace(0.0, 1.0, 401)
    centres = np.array([0.12, 0.39, 0.72, 0.97])
    signs = np.array([1.0, -1.0, 1.0, -1.0])

    def signal(delay: float) -> np.ndarray:
        bumps = [
            s * 10 * np.exp(-((z - c - delay) ** 2) / 0.002)
            for s, c in zip(signs, centres, strict=True)
        ]
        return np.sum(bumps, axis=0)

    labels = np.searchsorted((centres[:-1] + centres[1:]) / 2, z)
    base = extract_time_features(signal(0.0), labels)
    late = extract_time_features(signal(0.013), labels)
    np.testing.assert_allclose(late.peak_time_frac - base.peak_time_frac, 0.013, atol=2e-4)


def test_parabolic_refinement_is_sub_sample() -> None:
    z = np.linspace(0.0, 1.0, 21)
    y = -((z - 0.4321) ** 2)
    labels = np.array([0] * 6 + [0] * 6 + [1] * 3 + [2] * 3 + [3] * 3)
    f = extract_time_features(y, labels)
    assert f.peak_time_frac[0] == pytest.approx(0.4321, abs=1e-12)


def test_timestamps_and_duration() -> None:
    t = 3.0 + np.linspace(0.0, 1.2, 101)
    f = extract_time_features(CURVE.mean_deg, LABELS, t_s=t)
    np.testing.assert_allclose(f.peak_time_frac, TARGET.peak_time_frac, atol=1e-12)
    g = extract_time_features(CURVE.mean_deg, LABELS, t_s=t, duration_s=2.4)
    np.testing.assert_allclose(g.peak_time_frac, TARGET.peak_time_frac / 2, atol=1e-12)


def test_average_of_four_cycles() -> None:
    fs = [extract_time_features(CURVE.mean_deg + d, LABELS) for d in (0.0, 1.0, 2.0, 3.0)]
    avg = average_time_features(fs)
    np.testing.assert_allclose(avg.peak_angle_deg, TARGET.peak_angle_deg + 1.5, atol=1e-12)
    with pytest.raises(FeatureError, match="at least one"):
        average_time_features([])


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda y, p, t: (np.where(np.arange(101) == 5, np.nan, y), p, t), "NaN or inf"),
        (lambda y, p, t: (np.where(np.arange(101) == 5, np.inf, y), p, t), "NaN or inf"),
        (lambda y, p, t: (y[:5], p[:5], None), "at least"),
        (lambda y, p, t: (y, np.where(p == 2, 1, p), t), "SWF is missing"),
        (lambda y, p, t: (y, np.where(p == 3, 7, p), t), "0..3"),
        (lambda y, p, t: (y, p, t[::-1]), "not strictly increasing"),
        (lambda y, p, t: (y, p[:-1], t), "phase has shape"),
        (lambda y, p, t: (y, p, t[:-1]), "t_s has shape"),
    ],
)
def test_bad_input_raises_named_error(mutate, match: str) -> None:  # type: ignore[no-untyped-def]
    y, p, t = mutate(CURVE.mean_deg.copy(), LABELS.copy(), np.linspace(0, 1.1, 101))
    with pytest.raises(FeatureError, match=match):
        extract_time_features(y, p, t_s=t)


def test_resample_cycle() -> None:
    y = resample_cycle(CURVE.mean_deg[::2], n=101)
    assert y.shape == (101,)
    assert y[0] == CURVE.mean_deg[0] and y[-1] == CURVE.mean_deg[100]
    with pytest.raises(FeatureError):
        resample_cycle([1.0, np.nan] * 10)


def test_harmonics_recover_a_trig_polynomial() -> None:
    coef = np.array([10.0, 3.0, -2.0, 0.5, 1.5, 0.0, -0.7])
    z = np.linspace(0.0, 1.0, 1001)
    est = harmonic_coefficients(harmonic_series(coef, z), n_harmonics=3)
    np.testing.assert_allclose(est, coef, atol=1e-3)


def test_harmonic_norm_identity_eq9() -> None:
    """(1/T)||x - x_target||^2 ~= 1/2 ||s||^2 (Cetindag et al. eq. 9).

    Exactly: mean (theta_N - target_N)^2 = (da0)^2 / 4 + 1/2 sum (da_n^2 + db_n^2).
    """
    target = harmonic_coefficients(CURVE.mean_deg)
    rng = np.random.default_rng(3)
    z = np.arange(400) / 400
    for _ in range(5):
        s = rng.normal(0.0, 2.0, target.shape)
        lhs = np.mean((harmonic_series(target + s, z) - harmonic_series(target, z)) ** 2)
        exact = s[0] ** 2 / 4 + 0.5 * float(s[1:] @ s[1:])
        assert lhs == pytest.approx(exact, rel=1e-9)
        s[0] = 0.0  # the paper's approximation holds when the mean offset is negligible
        lhs = np.mean((harmonic_series(target + s, z) - harmonic_series(target, z)) ** 2)
        assert lhs == pytest.approx(0.5 * float(s @ s), rel=1e-9)
    # On the measured cycle itself (not truncated), the identity holds up to the fit error.
    y = CURVE.mean_deg + 3.0 * np.sin(2 * np.pi * np.linspace(0, 1, 101))
    s = harmonic_coefficients(y) - target
    lhs = np.mean((y[:-1] - CURVE.mean_deg[:-1]) ** 2)
    assert lhs == pytest.approx(s[0] ** 2 / 4 + 0.5 * float(s[1:] @ s[1:]), rel=0.02)


def test_determinism() -> None:
    a = extract_time_features(CURVE.mean_deg, LABELS)
    b = extract_time_features(CURVE.mean_deg.copy(), LABELS.copy())
    assert a.peak_angle_deg.tobytes() == b.peak_angle_deg.tobytes()
    assert a.peak_time_frac.tobytes() == b.peak_time_frac.tobytes()


def test_harmonic_state_and_weights() -> None:
    from benchmarks.research.whole_cycle import harmonic_state, harmonic_weights, target_harmonics
    from tuner.costs import stage_cost

    target = target_harmonics(CURVE, 6)
    s0 = harmonic_state(CURVE.mean_deg, target)
    np.testing.assert_allclose(s0, 0.0, atol=1e-12)
    z = np.linspace(0.0, 1.0, 101)
    s = harmonic_state(CURVE.mean_deg + 2.0 * np.cos(2 * np.pi * 2 * z), target)
    np.testing.assert_allclose(s, np.eye(13)[3] * 2.0, atol=0.05)
    w = harmonic_weights(6)
    assert stage_cost(s, np.zeros(3), w) == pytest.approx(0.5 * float(s @ s))
    with pytest.raises(FeatureError, match="target_coefficients"):
        harmonic_state(CURVE.mean_deg, target[:-1])


def test_harmonics_with_duration_bridge_the_period() -> None:
    coef = np.array([10.0, 3.0, -2.0, 0.5, 1.5])
    n = 250
    t = 7.0 + np.arange(n) / 200.0  # 200 Hz, last sample 5 ms before the next heel strike
    y = harmonic_series(coef, np.arange(n) / n)
    est = harmonic_coefficients(y, n_harmonics=2, t_s=t, duration_s=n / 200.0)
    np.testing.assert_allclose(est, coef, atol=2e-3)
