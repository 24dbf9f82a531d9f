"""The cohort runner: identical results with 1 or 2 local workers and on Ray, resumable, CLI."""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
from pathlib import Path
from typing import Any

import pytest

from benchmarks.research.cohort import (
    CohortConfig,
    add_command,
    markdown,
    run_cohort,
    summarise,
)
from benchmarks.research.cohort_labels import LabelsError, load_labels, split_summaries


def _parse(argv: list[str]) -> argparse.Namespace:
    """argv as `kneetune cohort` hands it to the runner's own parser (server/cmd_cohort.py)."""
    parser = argparse.ArgumentParser(prog="kneetune")
    add_command(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(["cohort", *argv])


def _cfg(**kw: Any) -> CohortConfig:
    base: dict[str, Any] = dict(patients=2, seed=3, arms=("random", "loo"),
                                initial_impedance="start", max_updates=16,
                                validation_cycles=6, progress=False)  # fmt: skip
    return CohortConfig(**(base | kw))


def _strip(rep: dict[str, Any]) -> dict[str, Any]:
    """The parts that must not depend on how the tasks were run."""
    return {k: rep[k] for k in ("cohort", "initial_impedance", "trials", "summary", "table2")}


@pytest.fixture(scope="module")
def serial_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("c1") / "r.json"


@pytest.fixture(scope="module")
def serial(serial_path: Path) -> dict[str, Any]:
    return run_cohort(_cfg(workers=1), serial_path)


@pytest.mark.slow
def test_two_workers_give_the_serial_results(serial: dict[str, Any], tmp_path: Path) -> None:
    rep = run_cohort(_cfg(workers=2), tmp_path / "r.json")
    assert _strip(rep) == _strip(serial)
    trials = serial["trials"]
    assert {(t["arm"], t["patient"]) for t in trials} == {
        (a, p["name"]) for a in ("random", "loo") for p in serial["cohort"]["patients"]
    }
    for t in trials:
        assert set(t["first_success_update"]) == {"STF", "STE", "SWF", "SWE"}
        assert t["updates"] <= 16 and t["state"] in ("succeeded", "failed")
        fp = t["final_profile"]
        assert fp["update"] == t["updates"] and fp["cycles"] >= 1
        assert fp["rms_deg"] > 0 and 0 <= fp["out_of_band_frac"] <= 1
    assert set(serial["summary"]) == {"random", "loo"}
    for s in serial["summary"].values():
        assert {"success_rate", "median_updates", "mean_updates", "n"} <= set(s) and s["n"] == 2
        assert s["final_rms_deg_median"] > 0
    md = markdown(serial)
    assert "Table II" in md and serial["trials"][0]["patient"] in md
    assert f"{serial['summary']['random']['final_rms_deg_median']:.2f} |" in md
    assert (tmp_path / "r.md").exists() and (tmp_path / "r.png").stat().st_size > 1000


@pytest.mark.slow
def test_a_rerun_resumes_from_the_checkpoint(serial: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    first = run_cohort(_cfg(arms=("random",)), path)
    ckpt = path.with_name(path.name + ".partial.jsonl")
    n_done = len(ckpt.read_text().splitlines())
    again = run_cohort(_cfg(), path)  # adds the loo arm: only its 2 trials are new
    assert len(ckpt.read_text().splitlines()) == n_done + 2
    assert [t for t in again["trials"] if t["arm"] == "random"] == first["trials"]
    assert _strip(again) == _strip(serial)


@pytest.mark.slow
def test_ray_local_gives_the_serial_results(serial: dict[str, Any], tmp_path: Path) -> None:
    if importlib.util.find_spec("ray") is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install the optional extra 'ray' (pip install '.[ray]')")
        pytest.skip("Ray is not installed (optional extra 'ray'); CI runs this test")
    rep = run_cohort(_cfg(workers=2, ray="local"), tmp_path / "r.json")
    assert _strip(rep) == _strip(serial)


def test_cli_contract_and_summary_of_censored_failures(tmp_path: Path) -> None:
    args = _parse(
        ["--patients", "4", "--seed", "2", "--arms", "random,loo,pooled",
         "--initial-impedance", "random", "--workers", "2", "--json", str(tmp_path / "x.json"),
         "--ray", "local", "--features", "harmonic"]
    )  # fmt: skip
    from benchmarks.research.cohort import config_from_args

    cfg = config_from_args(args)
    assert cfg.arms == ("random", "loo", "pooled") and cfg.workers == 2 and cfg.ray == "local"
    # --spec values are JSON when they parse (a strict spec refuses "0.113" for a float)
    spec = _parse(["--spec", "session_model_every=0", "--spec", "mode=level"])
    assert config_from_args(spec).spec_options == {"session_model_every": 0, "mode": "level"}
    # the research variants are named presets (benchmarks.research.variants), not spec fields
    named = _parse(["--variant", "whole_cycle"])
    assert config_from_args(named).variant == "whole_cycle"
    with pytest.raises(ValueError, match="paper_scaling"):
        config_from_args(_parse(["--variant", "cycle"]))
    assert cfg.features == "harmonic" and cfg.initial_impedance == "random"
    with pytest.raises(ValueError, match="arms"):
        CohortConfig(arms=("loo",))
    fp = {"rms_deg": 4.0, "rms_z": 0.8, "out_of_band_frac": 0.2}
    trials = [
        {"success": True, "updates": 20, "phases_policy_updated": ["STF"], "policy_updates": 1,
         "safety_resets": 0, "final_profile": fp},
        {"success": False, "updates": 135, "phases_policy_updated": [], "policy_updates": 0,
         "safety_resets": 2, "final_profile": {k: 3 * v for k, v in fp.items()}},
        {"success": False, "updates": 135, "phases_policy_updated": [], "policy_updates": 0,
         "safety_resets": 0, "final_profile": None},  # no cycle recorded: not in the medians
    ]  # fmt: skip
    s = summarise(trials, 135)
    assert s["success_rate"] == 0.3333 and s["median_updates"] == 135 and s["n"] == 3
    assert s["final_rms_deg_median"] == 8.0 and s["final_rms_z_median"] == 1.6
    assert s["final_out_of_band_frac_median"] == 0.4
    s = summarise(trials[:2], 135)
    assert s["success_rate"] == 0.5 and s["median_updates"] == 77.5 and s["n"] == 2
    assert json.loads(json.dumps(s)) == s


def test_a_trial_whose_policy_changed_is_not_taken_from_the_checkpoint() -> None:
    """The checkpoint key of a task names its policy by digest: the same task with another
    pre-trained policy (the pre-training changed since the checkpoint) is a new task."""
    from benchmarks.research.cohort import _key

    task: dict[str, Any] = {"kind": "trial", "patient": "gen0_1", "arm": "loo", "seed": 3}
    a = {**task, "policy": {"SWE": {"H": [[1.0, 0.0], [0.0, 1.0]], "constant": 0.0}}}
    b = {**task, "policy": {"SWE": {"H": [[1.0, 0.0], [0.0, 2.0]], "constant": 0.0}}}
    assert _key(a) == _key(json.loads(json.dumps(a))) and _key(a) != _key(b)
    assert _key(task) == json.dumps(task, sort_keys=True)  # no policy: the key as before
    assert "policy_sha256" in json.loads(_key(a)) and "H" not in _key(a)


@pytest.mark.slow
def test_labels_split_reachable_and_unreachable_patients(
    serial: dict[str, Any], serial_path: Path, tmp_path: Path
) -> None:
    a, b = (p["name"] for p in serial["cohort"]["patients"])
    labels = tmp_path / "labels.jsonl"
    labels.write_text(
        json.dumps({"patient": a, "reachable": True, "evaluations": 40}) + "\n"
        + json.dumps({"patient": b, "reachable": True}) + "\n"
        + json.dumps({"patient": b, "reachable": False}) + "\n"  # a later row wins
        + json.dumps({"patient": "gen9_9", "reachable": True}) + "\n"  # not in the cohort
    )  # fmt: skip
    path = tmp_path / "l.json"  # the same trials, resumed from the serial run's checkpoint
    ckpt = serial_path.with_name(serial_path.name + ".partial.jsonl")
    path.with_name(path.name + ".partial.jsonl").write_text(ckpt.read_text())
    rep = run_cohort(_cfg(labels=str(labels)), path)
    assert rep["summary"] == serial["summary"]  # labels change no trial
    by = rep["by_reach"]
    assert by["patients"] == {"reachable": [a], "unreachable": [b]} and by["unlabelled"] == []
    for arm in ("random", "loo"):
        for group, name in (("reachable", a), ("unreachable", b)):
            (t,) = [t for t in serial["trials"] if t["arm"] == arm and t["patient"] == name]
            s = by["summary"][arm][group]
            assert s["n"] == 1 and s["success_rate"] == float(t["success"])
            assert s["median_updates"] == (t["updates"] if t["success"] else 16)
    md = markdown(rep)
    assert f"By reachability (labels {labels})" in md
    assert "| loo, unreachable | 1 |" in md and f"- reachable: {a}" in md
    args = _parse(["--labels", str(labels)])
    from benchmarks.research.cohort import config_from_args

    assert config_from_args(args).labels == str(labels)


def test_unlabelled_patients_are_in_neither_group_and_bad_labels_are_refused(
    tmp_path: Path,
) -> None:
    row = {"success": True, "updates": 20, "phases_policy_updated": [], "policy_updates": 0,
           "safety_resets": 0, "final_profile": None}  # fmt: skip
    trials = {"random": [row | {"patient": "p1"}, row | {"patient": "p2", "success": False}]}
    split = split_summaries(trials, {"p2": False}, lambda ts: summarise(ts, 135))
    assert split["patients"] == {"reachable": [], "unreachable": ["p2"]}
    assert split["unlabelled"] == ["p1"]
    assert split["summary"]["random"]["reachable"]["n"] == 0
    assert split["summary"]["random"]["unreachable"]["median_updates"] == 135
    both = tmp_path / "both.jsonl"  # one file, both targets: each state reads its own rows
    both.write_text(
        '{"patient": "p1", "reachable": false}\n'
        '{"patient": "p1", "reachable": true, "target": "harmonic"}\n'
        '{"patient": "p2", "reachable": true, "target": "time"}\n'
    )  # fmt: skip
    assert load_labels(both, "time") == {"p1": False, "p2": True}
    assert load_labels(both, "harmonic") == {"p1": True}
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"patient": "p1", "reachable": true}\n{"patient": "p2", "reachable": 1}\n')
    with pytest.raises(LabelsError, match=r"bad.jsonl:2: .*reachable \(true/false\)"):
        CohortConfig(labels=str(bad))
    with pytest.raises(LabelsError, match="give an existing labels file"):
        CohortConfig(labels=str(tmp_path / "missing.jsonl"))
