"""The CMA-ES reachability labels of benchmarks.reach_labels, on a tiny budget
(docs/research/tuning.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks.reach_labels import POPSIZE, RANDOM_RESTARTS, label, load_labels, main
from sim.params import DEFAULT_BOUNDS

BUDGET = POPSIZE + 1  # the start set and one generation per restart


def test_a_tiny_budget_labels_within_bounds_and_budget_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "labels.jsonl"
    assert main(["--budget", str(BUDGET), "--out", str(out), "gen0_35"]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["patient"] for r in rows] == ["gen0_35"]
    row = rows[0]
    assert row["target"] == "time" and row["budget"] == BUDGET
    rs = row["restarts"]
    assert [r["start"] for r in rs][:1] == ["start"]
    # restarts run until one passes the fresh check, at most 1 + RANDOM_RESTARTS
    assert [r["fresh_ok"] for r in rs] == [False] * (len(rs) - 1) + [row["reachable"]]
    assert len(rs) == 1 + RANDOM_RESTARTS or row["reachable"]
    assert all(1 <= r["evaluations"] <= BUDGET for r in rs)
    assert row["evaluations"] == sum(r["evaluations"] for r in rs)
    assert row["reachable"] == any(r["fresh_ok"] for r in rs)
    assert row["borderline"] == (row["reachable"] and row["best_score"] > 0.0)
    lo, hi = DEFAULT_BOUNDS.arrays()
    p = np.array(row["best_params"])
    assert p.shape == (4, 3) and np.all(p >= lo) and np.all(p <= hi)
    # the errors reported are those of the fresh check of the best set: they decide the label
    err = np.array(row["best_errors"])
    in_target = bool(np.all(np.abs(err[:, 0]) <= 1.5) and np.all(np.abs(err[:, 1]) <= 3.0))
    assert in_target == row["reachable"]
    if not row["reachable"]:  # the best of the restarts that all failed
        assert row["best_score"] == min(r["best_score"] for r in rs)
    # a rerun skips a labelled patient: the file is unchanged
    before = out.read_text()
    assert main(["--budget", str(BUDGET), "--out", str(out), "gen0_35"]) == 0
    assert out.read_text() == before
    assert load_labels(out) == {"gen0_35": row["reachable"]}


def test_labels_are_deterministic_given_the_seed() -> None:
    a = label("gen0_4", BUDGET, seed=1)
    b = label("gen0_4", BUDGET, seed=1)
    assert a == b


def test_the_harmonic_target_is_labelled_by_the_band() -> None:
    row = label("gen0_4", BUDGET, target="harmonic")
    assert row["target"] == "harmonic" and "best_errors" not in row
    assert row["reachable"] == any(r["fresh_ok"] for r in row["restarts"])
    assert all(1 <= r["evaluations"] <= BUDGET for r in row["restarts"])


def test_bad_arguments_and_rows_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="budget 3"):
        label("gen0_4", 3)
    with pytest.raises(ValueError, match="target 'x'"):
        label("gen0_4", BUDGET, target="x")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"patient": "gen0_1", "reachable": true}\n{"patient": "gen0_2"}\n')
    with pytest.raises(ValueError, match=r"bad.jsonl:2: .*reachable"):
        load_labels(bad)


def test_bench_figures_split_by_the_labels_and_refuse_a_missing_file(tmp_path: Path) -> None:
    from benchmarks.__main__ import main as bench_main
    from benchmarks.bench_cohort import reach_figures
    from benchmarks.research.cohort import summarise
    from benchmarks.research.cohort_labels import split_summaries

    row = {"updates": 30, "phases_policy_updated": [], "policy_updates": 0, "safety_resets": 0}
    trials = {"random": [row | {"patient": "a", "success": True},
                         row | {"patient": "b", "success": False}]}  # fmt: skip
    by = split_summaries(trials, {"a": True, "b": False}, lambda ts: summarise(ts, 135))
    figs = reach_figures({"by_reach": by, "config": {"labels": "l.jsonl"}}, "table2_")
    assert figs["table2_random_reachable_success_rate"] == 1.0
    assert figs["table2_random_unreachable_median_updates"] == 135.0
    assert figs["table2_random_unreachable_n"] == 1 and figs["reach_unlabelled"] == 0
    assert reach_figures({"config": {"labels": None}}, "table2_") == {}
    assert bench_main(["--labels", str(tmp_path / "none.jsonl"), "tuner"]) == 2


def test_the_session_rule_relabels_a_set_by_its_updates_in_target(tmp_path: Path) -> None:
    """benchmarks.reach_rule walks a labelled best set as a session holding it and applies
    the session's success rule (8 of 10 updates in target); unreachable rows stay so."""
    from benchmarks.reach_rule import main as rule_main
    from benchmarks.reach_rule import rule_row, updates_in_target
    from sim.params import START_PARAMS

    start = START_PARAMS.to_array()
    hits = updates_in_target("default", start, "time", 10, seed=11)
    assert hits is not None and len(hits) == 10
    row = {"patient": "default", "target": "time", "reachable": True,
           "best_params": start.tolist()}  # fmt: skip
    out = rule_row(row, updates=10, seeds=1)
    assert out["global_reachable"] is True and out["rule_in_target"] == [sum(hits)]
    assert out["reachable"] == (sum(hits) >= 8)
    assert rule_row({**row, "reachable": False}, updates=10, seeds=1)["reachable"] is False
    labels, relabelled = tmp_path / "l.jsonl", tmp_path / "r.jsonl"
    labels.write_text(json.dumps({**row, "reachable": False}) + "\n")
    assert rule_main(["--labels", str(labels), "--out", str(relabelled), "--updates", "10"]) == 0
    assert load_labels(relabelled) == {"default": False}
    with pytest.raises(SystemExit):
        rule_main(["--labels", str(labels), "--out", str(relabelled), "--updates", "9"])
