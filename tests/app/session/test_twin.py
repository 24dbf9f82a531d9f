"""The virtual twin warm start (app.session.twin): a twin built from the record only, a
bounded and deterministic search, its gate, and sessions that start from its set."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from app.bus import Bus
from app.errors import ConflictError
from app.session.manager import SessionManager
from app.session.simbody import BODY_FIELDS
from app.session.twin import (
    HIDDEN_FIELDS,
    MAP_MIN_SETS,
    MODEL_MIN_SAMPLES,
    _gate,
    fit_twin_map,
    tune_twin,
    twin_patient,
)
from app.storage.store import Store
from benchmarks.research.variants import VARIANTS
from plant.types import ImpedanceParams
from sim.params import DEFAULT_BOUNDS, START_PARAMS
from sim.patients import POPULATION, PatientError, get_patient
from tests.waiting import wait_for
from tuner.session_model import ModelConfig, SessionModel


def _record(name: str) -> dict[str, object]:
    p = asdict(get_patient(name))
    return {k: p[k] for k in BODY_FIELDS}


def test_the_twin_knows_the_record_and_nothing_hidden() -> None:
    a, b = twin_patient(_record("gen3_0")), twin_patient(_record("gen3_2"))
    real = get_patient("gen3_0")
    for k in BODY_FIELDS:
        assert getattr(a, k) == getattr(real, k)
    for k in HIDDEN_FIELDS:  # the same for every person: the population centre
        assert getattr(a, k) == getattr(b, k)
        assert getattr(a, k) == pytest.approx((POPULATION[k].lo + POPULATION[k].hi) / 2, abs=1e-3)
    assert any(getattr(a, k) != getattr(real, k) for k in HIDDEN_FIELDS)
    empty = twin_patient({"body_mass_kg": None})
    assert empty.side == "right" and empty.height_m == pytest.approx(1.725)


def test_a_body_the_sim_cannot_walk_is_refused_by_name() -> None:
    with pytest.raises(PatientError, match="body_mass_kg"):
        twin_patient({"body_mass_kg": 140.0})


def test_the_search_stays_in_bounds_improves_and_repeats_bit_for_bit() -> None:
    lo, hi = DEFAULT_BOUNDS.arrays()
    far = ImpedanceParams.from_array(np.round(lo + 0.85 * (hi - lo), 4))
    runs = [
        tune_twin(_record("gen3_3"), far, DEFAULT_BOUNDS, budget=25, seed=4, safety_bound_deg=30.0)
        for _ in range(2)
    ]
    a, b = runs
    assert a.params == b.params and a.score == b.score
    assert a.evaluations <= 25
    assert a.score < a.start_score
    assert not DEFAULT_BOUNDS.violations(ImpedanceParams.from_mapping(a.params))
    with pytest.raises(ValueError, match="budget"):
        tune_twin(_record("gen3_3"), far, DEFAULT_BOUNDS, budget=5, seed=4, safety_bound_deg=12)


def _walked(
    jac: np.ndarray, v0: np.ndarray, n: int, seed: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Sets around v0 (range fractions) and their errors on a plant whose errors are
    linear, e = 0.3 + jac (v - v0), plus a curvature far from v0 that a local map ignores."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = np.clip(v0 + rng.normal(0.0, 0.1, v0.size), 0.0, 1.0)
        far = max(0.0, float(np.linalg.norm(v - v0)) - 0.6) ** 2
        out.append((v, 0.3 + jac @ (v - v0) + far))
    return out


def test_the_twin_map_is_the_local_slope_of_the_errors_over_the_12_parameters() -> None:
    rng = np.random.default_rng(0)
    jac = rng.normal(0.0, 4.0, (8, 12))
    v0 = np.full(12, 0.5)
    got = fit_twin_map(_walked(jac, v0, 200, 1), v0)
    assert got is not None and got.shape == (8, 12)
    assert np.max(np.abs(got - jac)) < 0.05 * np.max(np.abs(jac))
    assert fit_twin_map(_walked(jac, v0, MAP_MIN_SETS - 1, 1), v0) is None


def test_with_the_twin_map_the_session_model_steps_from_its_first_update() -> None:
    """On a linear person whose slopes are the twin's but whose errors are not, the model
    with the twin's map as prior steps from the first update and brings every error in;
    without a prior it has no model for its first 15 updates."""
    rng = np.random.default_rng(2)
    jac = rng.normal(0.0, 4.0, (8, 12))  # errors over the tolerances, per range fraction
    z_in = np.full(12, 0.5)  # the person's in-target set
    person = lambda z: jac @ (z - z_in)  # noqa: E731
    z = z_in + 0.1 * rng.choice([-1.0, 1.0], 12)  # the twin's set: off for this person
    twin = SessionModel(ModelConfig(prior_min_samples=MODEL_MIN_SAMPLES), prior=jac.tolist())
    alone = SessionModel()
    alone.add(z, person(z))
    assert alone.propose(np.zeros(12), np.ones(12)) is None
    before = float(np.sum(person(z) ** 2))
    for _ in range(6):
        twin.add(z, person(z))
        step = twin.propose(np.zeros(12), np.ones(12))
        assert step is not None
        twin.taken(step)
        z = np.clip(z + step.dz, 0.0, 1.0)
    assert np.all(np.abs(person(z)) <= 1.0) and float(np.sum(person(z) ** 2)) < 0.01 * before


def test_the_gate_refuses_what_no_session_may_start_from() -> None:
    ok = 0.0
    lo, _ = DEFAULT_BOUNDS.arrays()
    below = ImpedanceParams.from_array(lo - 0.5)
    assert _gate(START_PARAMS, DEFAULT_BOUNDS, ok, 12.0, True) == (True, "")
    refused = _gate(below, DEFAULT_BOUNDS, ok, 12.0, True)
    assert not refused[0] and "outside the plant's bounds" in refused[1]
    assert "fell" in _gate(START_PARAMS, DEFAULT_BOUNDS, None, 12.0, True)[1]
    assert "safety bound" in _gate(START_PARAMS, DEFAULT_BOUNDS, 13.0, 12.0, True)[1]
    assert "nothing better" in _gate(START_PARAMS, DEFAULT_BOUNDS, ok, 12.0, False)[1]


@pytest.fixture
def manager(tmp_path: Path) -> Iterator[SessionManager]:
    store = Store(tmp_path / "twin.db")
    m = SessionManager(store, Bus(history=5000))
    yield m
    m.shutdown()
    store.close()


def _session(
    m: SessionManager,
    evaluations: int,
    initial: ImpedanceParams,
    approve: bool = False,
    pretrain: bool = False,
) -> str:
    patient = m.store.create_patient({"name": "Twin Patient", **_record("gen3_3")})
    s = m.create(
        {
            "patient_id": patient["id"],
            "plant": {"kind": "sim", "preset": "gen3_3", "pace": None},
            "initial_params": initial.to_mapping(),
            "max_updates": 3,
            "approve_mode": approve,
            "seed": 2,
            "twin": {"evaluations": evaluations, "ensemble": 1, "pretrain": pretrain},
        },
        "tester",
        VARIANTS["product"],  # the research harness's path: a generated patient
    )
    return str(s["id"])


def test_a_session_starts_from_the_twin_set(manager: SessionManager) -> None:
    lo, hi = DEFAULT_BOUNDS.arrays()
    far = ImpedanceParams.from_array(np.round(lo + 0.8 * (hi - lo), 4))
    sid = _session(manager, 25, far, approve=True)
    twin = manager.wait_twin(sid, 300)
    assert twin is not None and twin["state"] == "done" and twin["accepted"], twin
    assert twin["params"] != far.to_mapping()
    ready = [e for e in manager.store.list_events(sid) if e["kind"] == "twin_ready"]
    assert len(ready) == 1 and ready[0]["details"]["params"] == twin["params"]
    assert manager.get(sid)["twin"] == twin
    manager.start(sid, "tester")
    # approve mode holds the first proposal: the knee still walks the set the session began on
    view = wait_for(
        lambda: (v := manager.get(sid))["proposal"] is not None and v, 300, what="a proposal"
    )
    assert view["knee_params"] == twin["params"]
    manager.stop(sid, "tester")


def test_start_waits_for_the_twin_and_shutdown_ends_its_search(
    manager: SessionManager,
) -> None:
    sid = _session(manager, 3000, START_PARAMS)
    with pytest.raises(ConflictError, match="still tuning") as e:
        manager.start(sid, "tester")
    assert e.value.field == "twin"
    assert manager.store.get_session(sid)["state"] == "created"
    manager.shutdown()  # asks the search to end with its best so far
    twin = manager.twin_of(sid)
    assert twin is not None and twin["state"] == "done" and twin["evaluations"] < 3000


def test_the_twin_policy_starts_the_phases_that_name_none(manager: SessionManager) -> None:
    lo, hi = DEFAULT_BOUNDS.arrays()
    far = ImpedanceParams.from_array(np.round(lo + 0.7 * (hi - lo), 4))
    sid = _session(manager, 13 + 2 * 12, far, approve=True, pretrain=True)
    twin = manager.wait_twin(sid, 600)
    assert twin is not None and twin["state"] == "done" and twin["accepted"], twin
    trained = twin["policy_phases"]
    assert trained and set(trained) | set(twin["policy_refused"]) == {"STF", "STE", "SWF", "SWE"}
    policy = manager.store.get_policy(twin["policy_id"])["data"]
    assert sorted(policy["phases"]) == trained and policy["name"] == "virtual twin"
    # the twin's map over the 12 parameters goes with the policy (app.session.twin.fit_twin_map)
    twin_map = np.asarray(policy["model_map"])
    assert twin_map.shape == (8, 12) and np.all(np.isfinite(twin_map))
    spec = manager.store.get_session(sid)["spec"]
    assert spec["initial_params"] == twin["params"]
    assert ready_entered(manager, sid) == far.to_mapping()
    for p in ("STF", "STE", "SWF", "SWE"):
        opt = spec["phases"][p]
        if p in trained:
            assert (opt["initial_policy"], opt["policy_id"]) == ("pretrained", twin["policy_id"])
        else:
            assert opt["initial_policy"] == "zero"
    manager.start(sid, "tester")  # the learners load the twin policy (or refuse to start)
    wait_for(lambda: manager.get(sid)["proposal"] is not None, 300, what="a proposal")
    manager.stop(sid, "tester")
    # the session model starts from it, in the model's units (each row over its tolerance)
    prior = np.asarray(manager.store.engine_state(sid)["model"]["prior"])
    tol = np.tile([1.5, 0.03], 4)[:, None]
    np.testing.assert_allclose(prior, twin_map / tol, rtol=1e-9)
    from app.report.data import gather
    from app.report.fmt import identity_rows

    rows = dict(identity_rows(gather(manager.store, sid)))
    assert rows["Start"].startswith("virtual twin of the patient record: 37 parameter sets")
    assert ", ".join(trained) in rows["Start"]


def ready_entered(m: SessionManager, sid: str) -> object:
    """The initial parameters the clinician entered, kept with the twin result."""
    ev = [e for e in m.store.list_events(sid) if e["kind"] == "twin_ready"]
    return ev[-1]["details"]["entered_params"]


def test_the_cohort_twin_arm_gives_the_twin_only_the_record() -> None:
    from benchmarks.research.cohort import ARMS, CohortConfig, CohortRun

    assert "twin" in ARMS
    run = CohortRun(CohortConfig(patients=2, seed=3, arms=("random", "twin"), progress=False))
    real = asdict(get_patient("gen3_4"))
    task = run._twin_trial({"name": "gen3_4", "index": 4, "patient": real}, {"x": 1})
    assert task["record"] == {k: real[k] for k in BODY_FIELDS}
    assert not set(task["record"]) & set(HIDDEN_FIELDS)
    assert task["spec_options"]["twin"]["evaluations"] >= 13
    assert (task["arm"], task["initial"], task.get("policy")) == ("twin", {"x": 1}, None)
    cfg = CohortConfig(patients=2, arms=("random", "twin"), spec_options={"twin": {"ensemble": 1}})
    ablated = CohortRun(cfg)._twin_trial({"name": "gen3_4", "index": 4, "patient": real}, {})
    assert ablated["spec_options"]["twin"] == {**task["spec_options"]["twin"], "ensemble": 1}
    other = CohortRun(cfg)._trial({"name": "gen3_4", "index": 4}, "random", "table2", {})
    assert "spec_options" not in other  # the other arms never start from a twin


def test_the_proposal_panel_names_the_twin_map() -> None:
    from app.clinic.explain import proposer_text

    model = {"samples": 2, "trust_radius_pct": 8.0, "fitted_cost": 4.0, "predicted_cost": 1.0,
             "fitted_weighted_cost": 1.0, "predicted_weighted_cost": 0.5,
             "prior": True}  # fmt: skip
    row = {"proposer": "session_model", "model": model}
    assert "population response" in proposer_text(row)
    twin = proposer_text({**row, "model": {**model, "prior_source": "twin"}})
    assert "virtual twin's map of every phase's errors over the 12 parameters" in twin
    assert "population response" not in twin
