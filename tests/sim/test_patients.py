"""Virtual patients: presets, validation, generated patients."""

from __future__ import annotations

import pytest

from sim.patients import (
    PRESETS,
    Patient,
    PatientError,
    UnknownPatientError,
    get_patient,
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
