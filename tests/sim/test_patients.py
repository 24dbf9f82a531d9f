"""Virtual patients: presets, validation, random cohorts."""

from __future__ import annotations

import numpy as np
import pytest

from sim.patients import (
    PRESETS,
    Patient,
    PatientError,
    UnknownPatientError,
    cohort,
    get_patient,
    random_patient,
)


def test_presets_span_light_heavy_short_tall_slow_fast() -> None:
    assert len(PRESETS) >= 5 and "default" in PRESETS
    ps = list(PRESETS.values())
    assert min(p.body_mass_kg for p in ps) <= 60 and max(p.body_mass_kg for p in ps) >= 100
    assert min(p.height_m for p in ps) <= 1.6 and max(p.height_m for p in ps) >= 1.9
    cad = [p.cadence_steps_per_min for p in ps]
    assert min(cad) <= 95 and max(cad) >= 118
    assert {p.side for p in ps} == {"left", "right"}


def test_unknown_preset_lists_the_presets() -> None:
    with pytest.raises(UnknownPatientError) as e:
        get_patient("nobody")
    for name in PRESETS:
        assert name in str(e.value)


@pytest.mark.parametrize(
    ("field", "value"),
    [("body_mass_kg", 300.0), ("height_m", 1.0), ("variability", 2.5), ("hip_offset_deg", 9.0)],
)
def test_out_of_range_fields_are_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(PatientError, match=f"Patient.{field}="):
        Patient("x", **{field: value})  # type: ignore[arg-type]


def test_cohort_is_reproducible_and_valid() -> None:
    a, b = cohort(8, seed=5), cohort(8, seed=5)
    assert a == b
    assert len({p.name for p in a}) == 8
    assert cohort(8, seed=6) != a
    p = random_patient(np.random.default_rng(1))
    assert 1.45 <= p.height_m <= 2.05 and 0.0 <= p.variability <= 2.0
