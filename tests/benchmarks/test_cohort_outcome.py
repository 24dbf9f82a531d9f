"""The cohort's per-trial `outcome` (research.cohort.trial_outcome) from a session's events."""

from __future__ import annotations

from typing import Any

from benchmarks.research.cohort import summarise, trial_outcome

FOUND = {
    "kind": "out_of_reach",
    "update_index": 51,
    "details": {
        "diagnosed_at_update": 51,
        "cause": "timing_shift",
        "unreachable": [{"phase": "SWE", "feature": "timing", "target": 96.7,
                         "achievable": 91.3, "tolerance": 3.0, "unit": "% of the cycle",
                         "direction": "early"}],
    },
}  # fmt: skip
OTHER = {"kind": "phase_success", "update_index": 12, "details": {}}


def test_outcomes_and_the_counts_of_the_summary() -> None:
    assert trial_outcome(True, [OTHER]) == {"outcome": "succeeded"}
    assert trial_outcome(False, [OTHER]) == {"outcome": "failed"}
    out = trial_outcome(False, [OTHER, FOUND])
    assert out == {
        "outcome": "unreachable",
        "diagnosed_at_update": 51,
        "unreachable_cause": "timing_shift",
        "unreachable": [{"phase": "SWE", "feature": "timing", "target": 96.7, "achievable": 91.3}],
    }
    wrong = trial_outcome(True, [FOUND])
    assert wrong == {"outcome": "succeeded", "false_unreachable_at_update": 51}
    base: dict[str, Any] = {"phases_policy_updated": [], "policy_updates": 0,
                            "safety_resets": 0, "final_profile": None}  # fmt: skip
    trials = [
        {**base, "success": False, "updates": 135, **out},
        {**base, "success": True, "updates": 40, **wrong},
        {**base, "success": False, "updates": 135, "outcome": "failed"},
    ]
    s = summarise(trials)
    assert (s["unreachable"], s["false_unreachable"], s["n"]) == (1, 1, 3)
