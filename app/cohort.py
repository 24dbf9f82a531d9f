"""Pre-trained against random start over a cohort of virtual patients (PICE paper, test 2).

Protocol: one data-collection session per patient with a random initial policy (the
"previous experiments"); offline PICE pre-training (Algorithm 1) on the pooled samples of
those sessions; then, per patient, a new session from a random initial policy and one from
the pre-trained policy, same seed and start parameters. Updates to success of a failed
session are counted as the limit (censored) and reported with the success rate.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from app.pretrain import pretrain
from app.session.manager import SessionManager
from plant.types import PHASES


@dataclass(frozen=True)
class Trial:
    """Outcome of one session."""

    session_id: str
    preset: str
    start: str
    seed: int
    state: str
    updates: int
    policy_updates: int

    @property
    def success(self) -> bool:
        return self.state == "succeeded"


def run_trial(
    manager: SessionManager,
    preset: str,
    seed: int,
    start: str,
    policy_id: str | None = None,
    max_updates: int = 135,
    mode: str = "level",
) -> Trial:
    """Run one full sim session on a fresh virtual patient for `preset`."""
    from sim.params import START_PARAMS

    store = manager.store
    patient = store.create_patient({"name": f"Virtual patient ({preset})", "preset": preset})
    phase = {"initial_policy": start, "policy_id": policy_id}
    s = manager.create(
        {
            "patient_id": patient["id"],
            "plant": {"kind": "sim", "preset": preset, "pace": None},
            "mode": mode,
            "initial_params": START_PARAMS.to_mapping(),
            "phases": {p: dict(phase) for p in PHASES},
            "max_updates": max_updates,
            "seed": seed,
        },
        "cohort",
    )
    manager.start(s["id"], "cohort")
    end = manager.wait(s["id"])
    ups = store.list_updates(s["id"])
    pol = sum(v["policy_updates"] for v in ups[-1]["phases"].values()) if ups else 0
    return Trial(s["id"], preset, start, seed, end["state"], int(end["update_index"]), pol)


def compare_starts(
    manager: SessionManager,
    presets: list[str],
    seed: int = 0,
    max_updates: int = 135,
) -> dict[str, Any]:
    """Collect, pre-train on the pooled samples, then random vs pre-trained per patient."""
    collect = [
        run_trial(manager, p, seed + 1000 + i, "random", max_updates=max_updates)
        for i, p in enumerate(presets)
    ]
    pid = pretrain(
        manager.store,
        {
            "session_ids": [t.session_id for t in collect],
            "mode": "level",
            "name": "cohort pre-training",
        },
    )
    random_trials, pre_trials = [], []
    for i, p in enumerate(presets):
        random_trials.append(run_trial(manager, p, seed + i, "random", max_updates=max_updates))
        pre_trials.append(run_trial(manager, p, seed + i, "pretrained", pid, max_updates))

    def stats(ts: list[Trial]) -> dict[str, Any]:
        ups = [t.updates for t in ts]
        return {
            "updates": ups,
            "mean_updates": sum(ups) / len(ups),
            "success": [t.success for t in ts],
            "success_rate": sum(t.success for t in ts) / len(ts),
            "policy_updates": [t.policy_updates for t in ts],
        }

    return {
        "policy_id": pid,
        "presets": presets,
        "collection": [asdict(t) for t in collect],
        "random": stats(random_trials),
        "pretrained": stats(pre_trials),
    }
