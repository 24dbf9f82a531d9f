"""Words equal state (docs/dev/app.md "Words equal state"): every event whose text names
parameters lists the phases and values that the plant really received, both the stored
message and the clinician's sentence (app.clinic.wording.clinician_text). Real MuJoCo plants
(SimPlant.received: every set the simulated knee took, in order) driven by the real manager:
start, an edited approval, a rejection, an override that makes one phase violate the safety
bound, its per-phase safety reset, stop, deployment, a failure, an e-stop and its release."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.clinic.wording import clinician_text
from app.paramtext import DECIMALS
from plant.types import PHASES, ImpedanceParams, PhaseParams
from sim.params import START_PARAMS
from sim.plant import SimPlant
from tests.app.clinic.test_deploy import Rig, _sim, until
from tests.paramwords import parse_values

BAD_SWF = START_PARAMS.replace_phase("SWF", PhaseParams(0.55, 68.0, 0.005)).replace_phase(
    "STF", PhaseParams(6.0, 7.5, 0.06)
)  # swing flexes far too much: SWF passes the bound; STF's new K does not


def matches(named: dict[str, dict[str, float]], got: ImpedanceParams) -> bool:
    return all(
        abs(getattr(got[p], n) - v) <= 0.5 * 10.0 ** -DECIMALS[n] + 1e-12
        for p, vals in named.items()
        for n, v in vals.items()
    )


def _check_session(r: Rig, sid: str, received: list[ImpedanceParams]) -> list[str]:
    """Every event naming values matches, in order, a set the plant received; returns the
    kinds checked."""
    at, checked = 0, []
    for e in r.store.list_events(sid):
        named = parse_values(e["message"])
        said = parse_values(clinician_text(e["kind"], e["phase"], e["message"], e["actor"]))
        assert said == named, (e["kind"], e["message"])
        if not named:
            continue
        hit = next((i for i in range(at, len(received)) if matches(named, received[i])), None)
        assert hit is not None, (e["kind"], e["message"], received[at:])
        at = hit
        checked.append(e["kind"])
    return checked


def test_every_text_that_names_values_names_what_the_plant_received(tmp_path: Path) -> None:
    r = Rig(tmp_path)
    spec: dict[str, Any] = {
        "patient_id": r.patient, "plant": _sim(), "max_updates": 60, "approve_mode": True,
        "initial_params": START_PARAMS.to_mapping(), "safety_bound_deg": 8.0,
    }  # fmt: skip
    sid = r.mgr.create(spec, "tester")["id"]
    r.mgr.start(sid, "tester")
    until(lambda: r.mgr.get(sid)["proposed"] is not None, "a proposal")
    proposed = ImpedanceParams.from_mapping(r.mgr.get(sid)["proposed"])
    edited = proposed.replace_phase("STE", PhaseParams(4.25, 10.5, 0.055))
    r.mgr.approve(sid, "clin", edited)
    until(lambda: r.mgr.get(sid)["proposed"] is not None, "a second proposal")
    r.mgr.reject(sid, "clin")
    r.mgr.set_approve_mode(sid, False, "clin")
    r.mgr.override(sid, BAD_SWF, "clin")
    until(
        lambda: any(e["kind"] == "safety_reset" for e in r.store.list_events(sid)),
        "the safety reset of SWF",
    )
    r.mgr.stop(sid, "clin")
    r.mgr.deploy(sid, "best", ImpedanceParams.from_mapping(
        r.mgr.deploy_options(sid)["choices"]["best"]["params"]), "clin")  # fmt: skip
    plants = [p for p in r.plants if isinstance(p, SimPlant)]
    received = [s for p in plants for s in p.received]
    kinds = _check_session(r, sid, received)
    for kind in ("started", "approved", "rejected", "override", "safety_reset", "stopped",
                 "deployed"):  # fmt: skip
        assert kind in kinds, (kind, kinds)

    # only the offending phase went back to the safe set, and the text says so
    reset = next(e for e in r.store.list_events(sid) if e["kind"] == "safety_reset")
    assert "SWF went back to the safe set" in reset["message"]
    assert "all 4 phases" not in reset["message"]
    assert parse_values(reset["message"])["SWF"]["theta_e_deg"] == START_PARAMS["SWF"].theta_e_deg
    assert "STF" not in parse_values(reset["message"])
    after = next(s for s in received if s["SWF"] == START_PARAMS["SWF"] and s is not received[0]
                 and received.index(s) > received.index(BAD_SWF))  # fmt: skip
    # STF was not reset: its K stays near the override's 6.0 (the learner's step), not the 5.0
    assert abs(after["STF"].k_nm_per_deg - BAD_SWF["STF"].k_nm_per_deg) < 0.5
    assert after["STF"] != START_PARAMS["STF"]
    text = clinician_text(reset["kind"], reset["phase"], reset["message"], reset["actor"])
    assert "SWF went back to the safe set" in text and "all parameters" not in text


def test_the_texts_of_a_failure_an_estop_and_its_release_name_the_safe_set(
    tmp_path: Path,
) -> None:
    r = Rig(tmp_path)
    failed = r.mgr.create({"patient_id": r.patient, "plant": _sim(), "max_updates": 1}, "t")
    r.mgr.start(failed["id"], "t")
    r.mgr.wait(failed["id"], 120)
    assert r.store.get_session(failed["id"])["state"] == "failed"
    first = r.plants[-1]
    assert isinstance(first, SimPlant)
    assert "failed" in _check_session(r, failed["id"], first.received)

    sid = r.mgr.create({"patient_id": r.patient, "plant": _sim(), "max_updates": 50}, "t")["id"]
    r.mgr.start(sid, "t")
    until(lambda: r.store.get_session(sid)["update_index"] >= 1, "an update")
    r.mgr.estop(sid, "clin")
    r.mgr.wait(sid, 30)
    latch = r.mgr.get(sid)["safety"]["latch"]
    assert latch is not None
    r.mgr.release_estop(sid, START_PARAMS, latch, "clin")
    plant = r.plants[-1]
    assert isinstance(plant, SimPlant)
    kinds = _check_session(r, sid, plant.received)
    assert "estop" in kinds and "estop_released" in kinds
    for e in r.store.list_events(sid):
        if e["kind"] in ("estop", "estop_released"):
            named = parse_values(e["message"])
            assert set(named) == set(PHASES) and matches(named, START_PARAMS)
