"""The plant-neutral types: parameter bounds (declared once, tested at their edges) and
parameter mappings with errors that name the field and the fix."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from plant.types import (
    PHASES,
    ImpedanceParams,
    OutOfBoundsError,
    ParamBounds,
    UnknownPhaseError,
    distinct_g,
    outside,
    phase_index,
)
from sim.params import DEFAULT_BOUNDS, START_PARAMS

LO, HI = DEFAULT_BOUNDS.arrays()
wide = arrays(np.float64, (4, 3), elements=st.floats(-1e3, 1e3, allow_nan=False))


@given(wide)
@settings(max_examples=200, deadline=None)
def test_clamp_lands_inside_is_idempotent_and_nearest(a: np.ndarray) -> None:
    p = ImpedanceParams.from_array(a)
    c = DEFAULT_BOUNDS.clamp(p)
    assert DEFAULT_BOUNDS.violations(c) == []
    assert DEFAULT_BOUNDS.clamp(c) == c
    # per coordinate, the clamp is the nearest point of the box
    assert np.allclose(np.abs(c.to_array() - a), np.maximum(np.maximum(LO - a, a - HI), 0.0))


@given(st.integers(0, 3), st.integers(0, 2), st.sampled_from(["lo", "hi"]))
def test_bounds_are_inclusive_and_refuse_just_outside(i: int, j: int, edge: str) -> None:
    a = START_PARAMS.to_array()
    a[i, j] = LO[i, j] if edge == "lo" else HI[i, j]
    DEFAULT_BOUNDS.check(ImpedanceParams.from_array(a))  # the edge itself is allowed
    step = 1e-9 * max(1.0, abs(a[i, j]))
    a[i, j] = a[i, j] - step if edge == "lo" else a[i, j] + step
    with pytest.raises(OutOfBoundsError) as e:
        DEFAULT_BOUNDS.check(ImpedanceParams.from_array(a))
    assert PHASES[i] in str(e.value) and "Choose values inside" in str(e.value)


def test_a_violation_prints_with_the_digits_that_show_it() -> None:
    box = ((1.0, 40.0, 0.1),) * 4, ((2.0, 56.0, 0.2),) * 4
    bounds = ParamBounds(lower=box[0], upper=box[1])
    a = np.array(bounds.lower) + 0.01
    a[2, 1] = 56.000001
    assert bounds.violations(ImpedanceParams.from_array(a)) == [
        "SWF.theta_e_deg=56.000001 outside [40, 56]"
    ]
    assert outside(1e6, 40, 56) == "1000000 outside [40, 56]"
    assert outside(20.000001, 0.0, 1.0) == "20.000001 outside [0, 1]"  # its value, not "20"
    assert outside(0.1 + 0.2, 0.0, 0.3) == "0.30000000000000004 outside [0, 0.3]"
    assert outside(float("nan"), -1e300, 1e300) == "nan outside [-1e+300, 1e+300]"
    assert distinct_g(float("nan"), float("nan"), 1.0) == ("nan", "nan", "1")
    assert distinct_g(150.00000001, 0.0, 150.0) == ("150.00000001", "0", "150")


@given(
    st.floats(-1e12, 1e12, allow_nan=False),
    st.floats(0, 1e6, allow_nan=False),
    st.integers(1, 10**6),
)
def test_a_value_just_outside_never_prints_as_its_bound(lo: float, width: float, ulps: int) -> None:
    """Up to a million ulps past either bound, the printed value reads back outside the
    printed range (distinct_g) and as itself (outside)."""
    hi = lo + width
    for v in (hi + ulps * abs(float(np.spacing(hi))), lo - ulps * abs(float(np.spacing(lo)))):
        assert not lo <= v <= hi
        text, lo_text, hi_text = distinct_g(v, lo, hi)
        assert not float(lo_text) <= float(text) <= float(hi_text), (v, lo, hi, text)
        shown, _, rest = outside(v, lo, hi).partition(" outside [")
        assert float(shown) == v and [float(x) for x in rest[:-1].split(", ")] == [lo, hi]


def test_non_finite_parameters_are_refused() -> None:
    a = START_PARAMS.to_array()
    a[2, 1] = np.nan
    with pytest.raises(OutOfBoundsError, match="finite"):
        ImpedanceParams.from_array(a)


def test_mapping_round_trip_and_errors_name_the_field() -> None:
    m = START_PARAMS.to_mapping()
    assert ImpedanceParams.from_mapping(m) == START_PARAMS
    with pytest.raises(UnknownPhaseError, match="use one of STF, STE, SWF, SWE"):
        ImpedanceParams.from_mapping({**m, "XYZ": m["STF"]})
    with pytest.raises(UnknownPhaseError, match="missing phases"):
        ImpedanceParams.from_mapping({k: v for k, v in m.items() if k != "SWE"})
    bad = {**m, "STE": {**m["STE"], "stiffness": 1.0}}
    with pytest.raises(ValueError, match="STE: unknown parameter"):
        ImpedanceParams.from_mapping(bad)
    short = {**m, "SWF": {"k_nm_per_deg": 0.3, "theta_e_deg": 50.0}}
    with pytest.raises(ValueError, match="SWF: missing parameter 'c_nms_per_deg'"):
        ImpedanceParams.from_mapping(short)
    assert phase_index("SWE") == 3
    assert START_PARAMS["SWF"] == START_PARAMS.swf
