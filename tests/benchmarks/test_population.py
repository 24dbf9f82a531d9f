"""The generated population: documented ranges, stable names, validation walks, hard cases."""

from __future__ import annotations

import dataclasses

import pytest

from benchmarks.research.population import validate, validated_cohort
from sim.patients import (
    HARD_CASES,
    POPULATION,
    PRESETS,
    UnknownPatientError,
    generate_patient,
    get_patient,
)
from sim.plant import SimPlant


def test_generated_patients_are_reproducible_named_and_inside_the_documented_ranges() -> None:
    ps = [generate_patient(4, i) for i in range(40)]
    assert ps == [generate_patient(4, i) for i in range(40)]
    assert generate_patient(5, 0) != ps[0]
    assert [p.name for p in ps] == [f"gen4_{i}" for i in range(40)]
    assert get_patient("gen4_7") == ps[7]  # a session spec can name a generated patient
    for p in ps:
        d = dataclasses.asdict(p)
        for key, r in POPULATION.items():
            if key in d:
                assert r.lo - 1e-9 <= d[key] <= r.hi + 1e-9, (p.name, key)
        bmi = p.body_mass_kg / p.height_m**2
        assert 18.0 <= bmi <= 36.5 or p.body_mass_kg in (50.0, 120.0)
    spread = {k: max(getattr(p, k) for p in ps) - min(getattr(p, k) for p in ps)
              for k in ("body_mass_kg", "height_m", "cadence_steps_per_min")}  # fmt: skip
    assert spread["body_mass_kg"] > 40 and spread["height_m"] > 0.3
    assert spread["cadence_steps_per_min"] > 25


def test_hard_cases_and_presets_resolve_and_unknown_names_list_them() -> None:
    assert {"heavy_slow", "light_fast", "high_variability"} <= set(HARD_CASES)
    assert set(PRESETS).isdisjoint(HARD_CASES)
    assert get_patient("heavy_slow").body_mass_kg >= 110
    assert get_patient("light_fast").cadence_steps_per_min >= 120
    assert get_patient("high_variability").variability == 2.0
    with pytest.raises(UnknownPatientError, match="heavy_slow"):
        get_patient("gen4")


def test_validation_rejects_a_start_far_outside_the_safety_margin() -> None:
    v = validate(generate_patient(1, 23), cycles=12, modes=("level",))
    assert not v.ok and v.reason is not None and v.reason.startswith("safety in level")


@pytest.mark.slow
def test_every_accepted_patient_and_hard_case_walks_50_cycles_without_a_fall() -> None:
    cohort = validated_cohort(3, seed=0, cycles=12)
    assert len(cohort.patients) == 3
    assert all(v.reason for v in cohort.rejected)  # every rejection says why
    for p in cohort.patients + list(HARD_CASES.values()):
        for mode in ("level", "ramp_up", "ramp_down"):
            plant = SimPlant(p, mode=mode, seed=1)
            cycles = plant.walk(50)
            assert plant.falls == 0, (p.name, mode)
            assert sum(not c.ok for c in cycles) <= 5, (p.name, mode)
