"""A third state kind is one class and one registry line: registered here (a toy kind whose
state is the peak error alone), a session on the real MuJoCo walker validates, learns,
records, and serves it to the dashboard with no other module changed."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.demo import create_virtual_patient
from app.errors import InvalidInputError
from app.session.learners import config_for
from app.session.manager import SessionManager
from app.session.specs import PhaseOptions, parse_spec
from tests.app.session.test_sim_sessions import manager  # noqa: F401  (the fixture)
from tuner.costs import CostWeights, PhaseScaling, stage_floor
from tuner.pice import PICEConfig
from tuner.quadratic import n_basis
from tuner.rules import TargetSet
from tuner.state_registry import STATE_KINDS
from tuner.statekind import PhaseReading

FloatArray = Any


class PeakKind:
    """A 1-number state: the phase's peak error / peak_deg (deg / deg)."""

    name = "peak"
    n_state = 1
    peak_timing = False
    model_judges_pretrained = False
    retry_pretrained = True
    plain = "peak angle only"

    def config(self, solver: str = "newton", duration_frac: float = 0.24) -> PICEConfig:
        return PICEConfig(
            n_state=1,
            n_action=3,
            solver=solver,
            batch_size=n_basis(1 + 3, False),
            q_floor=stage_floor(self.stage_weights()),
        )

    def stage_weights(self) -> CostWeights:
        return CostWeights(rs=np.eye(1))

    def state(self, r: PhaseReading, scaling: PhaseScaling) -> FloatArray:
        return np.array([r.peak_error_deg / scaling.peak_deg])

    def in_target(self, r: PhaseReading, tolerance: TargetSet) -> bool:
        return abs(r.peak_error_deg) <= tolerance.peak_deg

    def model_errors(self, r: PhaseReading, tolerance: TargetSet) -> list[float]:
        return [r.peak_error_deg / tolerance.peak_deg]

    def model_scale(
        self, scaling: PhaseScaling, tolerance: TargetSet, window_frac: float
    ) -> FloatArray:
        return np.array([scaling.peak_deg / tolerance.peak_deg])

    def model_text(
        self, fitted: FloatArray, predicted: FloatArray, tolerance: TargetSet
    ) -> dict[str, float]:
        return {"fitted_peak_error_deg": float(fitted[0]) * tolerance.peak_deg}

    def describe(self) -> dict[str, Any]:
        return {
            "name": "peak",
            "draws": ["peak_box"],
            "in_target_label": "peak in target",
            "in_target_title": "updates with the peak inside its tolerance",
        }


@pytest.fixture
def peak_kind(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(STATE_KINDS, "peak", PeakKind())  # the one registry line


def test_an_unregistered_kind_is_refused_by_name() -> None:
    with pytest.raises(InvalidInputError) as e:
        parse_spec({"patient_id": "p", "phases": {"STF": {"features": "peak"}}})
    assert e.value.field == "phases.STF.features"
    assert "use one of time, harmonic" in str(e.value)


@pytest.mark.slow
@pytest.mark.usefixtures("peak_kind")
def test_a_registered_third_kind_runs_a_sim_session(manager: SessionManager) -> None:  # noqa: F811
    assert config_for(PhaseOptions(features="peak")).n_state == 1
    patient = create_virtual_patient(manager.store, "default")
    spec = {
        "patient_id": patient["id"],
        "max_updates": 4,
        "phases": {"STF": {"features": "peak"}, "SWF": {"features": "harmonic"}},
    }
    s = manager.create(spec, "test")
    assert manager.get(s["id"])["state_kinds"]["STF"] == PeakKind().describe()
    manager.start(s["id"], "test")
    end = manager.wait(s["id"], 300)
    assert (end["state"], end["update_index"]) == ("failed", 4), end
    ups = manager.store.list_updates(s["id"])
    assert len(ups) == 4
    for u in ups:
        stf, swf, ste = u["phases"]["STF"], u["phases"]["SWF"], u["phases"]["STE"]
        assert stf["features"] == "peak" and len(stf["x"]) == 1
        assert swf["features"] == "harmonic" and len(swf["x"]) == 4
        assert ste["features"] == "time" and len(ste["x"]) == 2
        # the toy kind's own in-target rule decided the flag
        assert stf["in_target"] == (abs(stf["peak_error_deg"]) <= 1.5)
    assert manager.store.list_samples(s["id"])  # transitions of every kind were stored
