"""The reachability predictor fit of benchmarks.harmonic_reachable (docs/research/tuning.md)."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from benchmarks.harmonic_reachable import PREDICTOR_FIELDS, predictors
from sim.patients import Patient, get_patient


def _rows(rule: Callable[[Patient], bool], n: int = 40) -> list[dict[str, object]]:
    names = [f"gen0_{i}" for i in range(n)]
    return [{"patient": m, "in_target_at_best": rule(get_patient(m))} for m in names]


def test_a_field_that_decides_reachability_comes_first_with_its_sign() -> None:
    rows = _rows(lambda p: p.hip_offset_deg < 0.0)
    fits = predictors(rows)
    assert fits[0]["field"] == "hip_offset_deg"
    assert fits[0]["coef_per_sd"] < -1.0 and fits[0]["p_value"] < 0.001
    assert fits[0]["mean_reachable"] < 0.0 < fits[0]["mean_unreachable"]
    assert sorted(f["field"] for f in fits) == sorted(PREDICTOR_FIELDS)
    # the fields that played no part are weak on average
    rest = [f["lr_chi2"] for f in fits[1:]]
    assert sum(rest) / len(rest) < fits[0]["lr_chi2"] / 3


def test_rows_with_one_outcome_only_are_refused() -> None:
    with pytest.raises(ValueError, match="both outcomes"):
        predictors(_rows(lambda p: True, 5))
