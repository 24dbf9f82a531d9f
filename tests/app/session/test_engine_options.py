"""Per-phase options (harmonic features, fixed phases), the research harness's tuning
variants (LSPI, random start), approve mode, clinician override, concurrent sessions and
settings from the environment."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from app.errors import ConflictError
from app.settings import Settings
from benchmarks.research.variants import VARIANTS
from plant.types import ImpedanceParams
from tests.app.conftest import Harness
from tests.fakes import START
from tests.waiting import wait_for

H = Callable[..., Harness]


def test_phase_options_run(harness: H) -> None:
    h = harness()
    phases = {
        "STF": {"features": "harmonic"},
        "SWF": {"tune": False},
        "SWE": {"action_scale": [0.05, 2.0, 0.002]},
    }
    lspi = replace(VARIANTS["lspi"], random_policy=("STE", "SWE"))
    s = h.run(lspi, max_updates=35, phases=phases, seed=4)  # session-model steps after 16
    ups = h.store.list_updates(s["id"])
    assert len(ups) == s["update_index"] and (len(ups) == 35 or s["state"] == "succeeded")
    assert len(ups[0]["phases"]["STF"]["x"]) == 4  # harmonic: 1 harmonic + tail per window
    assert len(ups[0]["phases"]["STE"]["x"]) == 2
    assert all(u["phases"]["SWF"]["status"] == "fixed" for u in ups)
    assert all(u["params"]["SWF"] == START.to_mapping()["SWF"] for u in ups)
    assert any(u["phases"]["STE"]["proposer"] == "session_model" for u in ups)  # SWF kept even so
    assert ups[0]["phases"]["SWE"]["u"] != [0.0, 0.0, 0.0]  # random policy acts at once
    assert {x["features"] for x in h.store.list_samples(s["id"], phase="STF")} == {"harmonic"}
    snap = h.store.get_session(s["id"], with_engine=True)["engine"]
    assert snap is not None
    assert snap["variant"]["name"] == "lspi" and snap["variant"]["random_policy"] == ["STE", "SWE"]
    assert snap["phases"]["STE"]["learner"]["config"]["solver"] == "lstsq"


def test_the_api_spec_refuses_research_variants_by_field() -> None:
    """What only the research harness may choose is refused by name in a session spec."""
    from app.errors import InvalidInputError
    from app.session.specs import parse_spec

    research = [
        ({"timing": "cycle"}, "timing"),
        ({"action_scaling": "paper"}, "action_scaling"),
        ({"safety_reset": "all"}, "safety_reset"),
        ({"duration_scale_frac": 0.113}, "duration_scale_frac"),
        ({"phases": {"STE": {"algorithm": "lspi"}}}, "phases.STE.algorithm"),
        ({"phases": {"SWE": {"initial_policy": "random"}}}, "phases.SWE.initial_policy"),
        ({"plant": {"kind": "sim", "preset": "gen0_1"}}, "plant.preset"),
    ]
    for extra, field in research:
        with pytest.raises(InvalidInputError) as e:
            parse_spec({"patient_id": "p", **extra})
        assert e.value.field == field and "kneetune cohort" in (e.value.fix or "")
    gen = {"patient_id": "p", "plant": {"kind": "sim", "preset": "gen0_1"}}
    assert parse_spec(gen, generated_patients=True).plant.preset == "gen0_1"  # type: ignore[union-attr]


def test_approve_mode_holds_until_approved(harness: H) -> None:
    h = harness()
    s = h.manager.create(h.spec(approve_mode=True, max_updates=4), "tester")
    sid = s["id"]
    h.manager.start(sid, "tester")
    row = wait_for(lambda: _awaiting(h, sid), 10, what="the first proposal")
    plant = h.plants[0]
    proposed = ImpedanceParams.from_mapping(row["proposed"])
    assert proposed != START and proposed not in plant.applied  # nothing applied while waiting
    h.manager.approve(sid, "clin")
    assert plant.params == proposed  # approve returns once the proposal is applied
    row = wait_for(lambda: _awaiting(h, sid), 10, what="the second proposal")
    second = ImpedanceParams.from_mapping(row["proposed"])
    assert second != proposed
    walked = len(plant.walked)
    h.manager.reject(sid, "clin")
    assert "rejected" in [e["kind"] for e in h.store.list_events(sid)]  # recorded on return
    # rejected: the session walks on under the approved set, the rejected one never applied
    wait_for(lambda: len(plant.walked) > walked, 10, what="a walk after the rejection")
    assert plant.walked[walked] == proposed and second not in plant.applied
    first = h.store.list_updates(sid)[0]
    assert first["params"] == first["proposed"] == proposed.to_mapping()  # history: applied
    h.manager.stop(sid, "clin")
    with pytest.raises(ConflictError):
        h.manager.approve(sid, "clin")
    kinds = [e["kind"] for e in h.store.list_events(sid)]
    assert "approved" in kinds and "rejected" in kinds


def _awaiting(h: Harness, sid: str) -> dict[str, Any] | None:
    """The session row while a committed proposal waits for approve / reject, else None."""
    row = h.manager.get(sid)
    return row if row["reason"] == "awaiting approval" and row["proposed"] is not None else None


def test_override_is_bounds_checked_and_applied(harness: H) -> None:
    h = harness(delay_s=0.01)
    s = h.manager.create(h.spec(), "tester")
    sid = s["id"]
    h.manager.start(sid, "tester")
    arr = START.to_array()
    arr[2, 0] = 5.0  # SWF K far outside [0.05, 0.6]
    with pytest.raises(ConflictError) as e:  # the plant's bounds: a conflict with its plant
        h.manager.override(sid, ImpedanceParams.from_array(arr), "clin")
    assert "SWF.k_nm_per_deg" in str(e.value)
    arr[2, 0] = 0.4
    good = ImpedanceParams.from_array(arr)
    h.manager.override(sid, good, "clin")
    wait_for(lambda: good in h.plants[0].applied, 10, what="the override applied")
    h.manager.stop(sid, "clin")
    assert "override" in [e["kind"] for e in h.store.list_events(sid)]


def test_sessions_run_concurrently(harness: H) -> None:
    h = harness(delay_s=0.02)
    ids = [h.manager.create(h.spec(max_updates=10, seed=i), "t")["id"] for i in range(3)]
    for sid in ids:
        h.manager.start(sid, "t")
    assert all(h.manager.get(sid)["live"] for sid in ids)
    for sid in ids:
        assert h.manager.wait(sid, 30)["update_index"] == 10
    # at the same time, not one after another: the last session to walk its first cycle did so
    # before the first one to finish walked its last (each walk takes 40 x 0.02 s)
    spans = [[c["t_end_wall_s"] for c in h.store.list_cycles(sid)] for sid in ids]
    assert max(min(e) for e in spans) < min(max(e) for e in spans)


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from pydantic import ValidationError

    for name in Settings.model_fields:
        monkeypatch.delenv(f"KNEETUNE_{name.upper()}", raising=False)
    defaults = Settings()
    monkeypatch.setenv("KNEETUNE_DATA_DIR", str(tmp_path))
    s = Settings()  # the paths inside data_dir follow it
    assert s.database == tmp_path / "kneetune.db" and s.exports == tmp_path / "exports"
    env = {  # field: (KNEETUNE_ value, the value read); every field, none at its default
        "data_dir": (str(tmp_path), tmp_path),
        "db_path": (str(tmp_path / "other.db"), tmp_path / "other.db"),
        "host": ("127.0.0.2", "127.0.0.2"),
        "port": ("8123", 8123),
        "max_updates": ("50", 50),
        "cycles_per_update": ("6", 6),
        "safety_bound_deg": ("9.5", 9.5),
        "link_poll_s": ("0.25", 0.25),
        "sim_pace": ("2.0", 2.0),
        "exports_dir": (str(tmp_path / "out"), tmp_path / "out"),
    }
    assert set(env) == set(Settings.model_fields)
    for name, (raw, _) in env.items():
        monkeypatch.setenv(f"KNEETUNE_{name.upper()}", raw)
    s = Settings()
    for name, (_, value) in env.items():
        assert getattr(s, name) == value != getattr(defaults, name), name
    monkeypatch.setenv("KNEETUNE_PORT", "99999")
    with pytest.raises(ValidationError) as e:
        Settings()
    assert [err["loc"] for err in e.value.errors()] == [("port",)]
    for name, field in Settings.model_fields.items():
        assert field.description, f"Settings.{name} is undocumented"


def test_pause_while_awaiting_approval(harness: H) -> None:
    h = harness()
    s = h.manager.create(h.spec(approve_mode=True), "tester")
    sid = s["id"]
    h.manager.start(sid, "tester")
    wait_for(lambda: _awaiting(h, sid), 10, what="the first proposal")
    assert h.manager.pause(sid, "clin", timeout_s=5)["state"] == "paused"
    h.manager.resume(sid, "clin")
    row = wait_for(lambda: _awaiting(h, sid), 10, what="the proposal waiting again")
    assert row["state"] == "running" and row["update_index"] == 1
    h.manager.approve(sid, "clin")
    assert h.manager.stop(sid, "clin")["state"] == "stopped"


def test_stalled_deployed_phase_is_reactivated() -> None:
    from app.session.phase_tuner import STALL_UPDATES, PhaseTuner
    from tuner.online import OnlinePICE

    learner = OnlinePICE()
    learner.learning_active = False  # deployed by early stopping
    t = PhaseTuner.build("STE", True, "time", learner)
    for _ in range(STALL_UPDATES - 1):
        t.record_errors(1.6, 0.0)  # cost 0.035 < 0.043: the cost rule alone never reacts
    assert not t.stalled()
    t.record_errors(1.6, 0.0)
    assert t.stalled()
    t.record_errors(0.5, 0.0)  # back in target: the streak ends
    assert not t.stalled() and t.stall == 0


def test_a_spec_stored_with_research_fields_stays_readable() -> None:
    """Sessions stored before the tuning variant held the experiment fields keep reading
    (app.session.specs.stored_spec): those fields are dropped, a random start reads as zero."""
    from app.session.specs import stored_spec

    old = {"patient_id": "p", "timing": "cycle", "action_scaling": "paper",
           "safety_reset": "all", "duration_scale_frac": 0.113, "approve_mode": True,
           "phases": {"STE": {"algorithm": "lspi", "initial_policy": "random"},
                      "SWF": {"tune": False}}}  # fmt: skip
    spec = stored_spec(old)
    assert spec.approve_mode and not spec.phase("SWF").tune
    assert spec.phase("STE").initial_policy == "zero"
    assert "timing" not in spec.model_dump() and "algorithm" not in spec.phase("STE").model_dump()


def test_timing_scale_and_range_scaled_actions_reach_the_phase_tuners() -> None:
    from app.session.learners import config_for, make_learners
    from app.session.specs import PhaseOptions, parse_spec
    from sim.params import DEFAULT_BOUNDS

    weighted = VARIANTS["timing_weighted"]
    assert config_for(PhaseOptions()).early_stop_cost == 0.043
    corner = (1.5 / 8) ** 2 + 0.5 * (0.03 / 0.113) ** 2  # the target-set corner, 0.0704
    assert abs(config_for(PhaseOptions(), weighted).early_stop_cost - corner) < 1e-4
    spec = parse_spec({"patient_id": "p"})
    tuners = make_learners(None, spec, DEFAULT_BOUNDS, weighted)  # type: ignore[arg-type]
    swe = tuners[3].scaling
    assert swe.duration_frac == 0.113
    assert swe.action[0] == 0.05 and abs(swe.action[2] - 0.13 / 30) < 1e-12  # C: range / 30
    paper = make_learners(None, spec, DEFAULT_BOUNDS, VARIANTS["paper_scaling"])  # type: ignore[arg-type]
    assert paper[3].scaling.action == (0.05, 0.5, 0.0005)


def test_session_model_steps_are_recorded_bounded_and_explained(harness: H) -> None:
    """With the session model (the default, every 2nd update once it has 16 samples) some
    updates are proposed by it: each names its proposer in every phase's row with the errors
    it fitted and predicted, stays inside the bounds, and its transition is kept as a usable
    sample; off (session_model_every=0), the session model never proposes. In approve mode
    such a step waits like any other, explained as the model's."""
    from tests.fakes import BOUNDS

    h = harness()
    s = h.run(max_updates=40, seed=2)
    ups = h.store.list_updates(s["id"])
    by_model = [u for u in ups if u["phases"]["STF"]["proposer"] == "session_model"]
    assert by_model and ups.index(by_model[0]) >= 15  # 16 samples first
    for u in by_model:
        assert {p["proposer"] for p in u["phases"].values()} == {"session_model"}
        m = u["phases"]["SWE"]["model"]
        assert m["kind"] == "session_model" and m["predicted_cost"] < m["fitted_cost"]
        assert m["hinge"] is True  # a time-state session: the cost hinges at the tolerance
        assert BOUNDS.violations(ImpedanceParams.from_mapping(u["params"])) == []
    model_k = {u["update_index"] + 1 for u in by_model}  # the transition each step opened
    for x in h.store.list_samples(s["id"]):
        if x["update_index"] in model_k:
            assert x["usable"] == 1  # a real, applied action: usable offline
    again = harness()  # deterministic given the seed, model steps included
    s_again = again.run(max_updates=40, seed=2)
    assert [u["phases"] for u in again.store.list_updates(s_again["id"])] == [
        u["phases"] for u in ups
    ]
    plain = harness()  # the hinge off: the squared errors only, recorded as such
    s_plain = plain.run(max_updates=40, seed=2, session_model_hinge=False)
    plain_models = [
        u["phases"]["SWE"]["model"]
        for u in plain.store.list_updates(s_plain["id"])
        if u["phases"]["SWE"]["proposer"] == "session_model"
    ]
    assert plain_models and all(m["hinge"] is False for m in plain_models)
    off = harness()
    s_off = off.run(max_updates=40, seed=2, session_model_every=0)
    assert all(
        p["proposer"] != "session_model"
        for u in off.store.list_updates(s_off["id"])
        for p in u["phases"].values()
    )
    a = harness()
    sa = a.manager.create(a.spec(approve_mode=True, max_updates=30, seed=2), "tester")
    sid = sa["id"]
    a.manager.start(sid, "tester")
    for _ in range(30):
        wait_for(lambda: _awaiting(a, sid), 10, what="a proposal")
        view = a.manager.get(sid)["proposal"]
        if view["explanation"]["STF"]["proposer"] == "session_model":
            break
        a.manager.approve(sid, "clin")
    e = view["explanation"]["SWE"]
    assert e["proposer"] == "session_model" and e["predicted_cost_decrease"] is None
    assert e["proposer_text"].startswith("session model: a linear model of all phases")
    assert "beyond three quarters of its tolerance more" in e["proposer_text"]
    a.manager.stop(sid, "clin")
