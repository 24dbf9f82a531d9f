"""The clinician's target (tuner.target): the default is the normative target bit for bit,
edits stay within the clinical limits and name the field and the fix when they do not."""

from __future__ import annotations

import numpy as np
import pytest

from tuner.normative import load_curve, target_time_features
from tuner.rules import TargetSet
from tuner.target import CLINICAL_LIMITS, FIELDS, PhaseTarget, Target, TargetError


def test_the_default_target_is_the_normative_target_bit_for_bit() -> None:
    normative = target_time_features(load_curve("adult_natural"))
    t = Target()
    assert t.is_default
    a = t.absolute(normative)
    assert a.peak_angle_deg.tobytes() == normative.peak_angle_deg.tobytes()
    assert a.peak_time_frac.tobytes() == normative.peak_time_frac.tobytes()
    assert t.tolerances() == (TargetSet(),) * 4


def test_an_edited_phase_moves_only_its_own_target_and_tolerance() -> None:
    normative = target_time_features(load_curve("adult_natural"))
    t = Target().with_phase("SWE", timing_offset_frac=-0.04, timing_tol_frac=0.03)
    t = t.with_phase("STF", peak_tol_deg=2.0)
    assert not t.is_default
    a = t.absolute(normative)
    np.testing.assert_allclose(a.peak_time_frac - normative.peak_time_frac, [0, 0, 0, -0.04])
    np.testing.assert_array_equal(a.peak_angle_deg, normative.peak_angle_deg)
    assert t.phase("STF").tolerance() == TargetSet(peak_deg=2.0, duration_frac=0.03)
    assert t.phase("SWE").timing_offset_frac == -0.04
    assert Target.from_mapping(t.to_mapping()) == t
    assert Target.from_mapping(None) == Target() == Target.from_mapping({})


@pytest.mark.parametrize("name", FIELDS)
def test_each_field_is_refused_beyond_its_clinical_limit_naming_it(name: str) -> None:
    lim = CLINICAL_LIMITS[name]
    assert getattr(Target().with_phase("STE", **{name: lim.high}).phase("STE"), name) == lim.high
    for bad in (lim.high + 1e-3, lim.low - 1e-3, float("nan")):
        with pytest.raises(TargetError) as e:
            Target().with_phase("STE", **{name: bad})
        assert e.value.field == f"STE.{name}"
        assert f"{lim.low:g}" in e.value.fix and lim.unit in e.value.fix


def test_unknown_phases_and_fields_are_refused() -> None:
    with pytest.raises(TargetError) as e:
        Target().with_phase("XYZ", peak_tol_deg=2.0)
    assert e.value.field == "phase" and "SWE" in e.value.fix
    with pytest.raises(TargetError) as e:
        Target.from_mapping({"SWF": {"peak_tolerance": 2.0}})
    assert e.value.field == "peak_tolerance" and "peak_tol_deg" in e.value.fix
    with pytest.raises(TargetError):
        Target((PhaseTarget(),) * 3)
