"""The session's own success rule at a global search's best set: could a session that found
that set succeed on it?

`python -m benchmarks.reach_rule --labels FILE --out FILE2 [--updates N] [--seeds K]` reads a
labels file of benchmarks.reach_labels and writes a labels file of the same form whose
`reachable` says whether the success rule of a session (tuner.rules.is_success: 8 of 10
consecutive updates in target) is met at the row's best set. The global search labels a
patient reachable when its best set is in target on one fresh 8-cycle walk; at the target
set's edge such a set is in target on some updates and out on others, and the session's rule
then cannot be met even on it.

For every row FILE labels reachable, the best set is walked as a session holding it walks
it: one continuous SimPlant per seed (plant seeds PLANT_SEED .. PLANT_SEED + K - 1), one
cycle dropped, then N updates of CYCLES_PER_UPDATE cycles, each observed as the session
observes it (app.session.observe, stance/swing timing) and judged by the target's state
kind (time: every phase's peak and timing in the default target set; harmonic: the cycle's
band cost at most its edge). The set passes when some 10 consecutive updates hold 8 in
target on one of the seeds. Rows of FILE labelled unreachable are copied unreachable. Row
fields: those of FILE, and `global_reachable` (FILE's label), `rule_in_target` (per seed, the
updates in target), `rule_updates` (N), `rule_seeds` (K). Deterministic.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

PLANT_SEED = 11
"""First plant seed of the walks (the search used 5 and its fresh check 6)."""
CYCLES_PER_UPDATE = 4
"""Cycles per update, the sessions' default (app.session.specs SessionSpec.cycles_per_update)."""
UPDATES = 30
SEEDS = 2


def updates_in_target(
    patient: str, params: np.ndarray, target: str, updates: int, seed: int
) -> list[bool] | None:
    """Per update, in target or not, of the set params (4, 3) held for `updates` updates on
    one plant (seed); None when the patient falls."""
    from app.session.observe import Targets, observe
    from plant.types import ImpedanceParams, PlantFaultError
    from sim.plant import SimPlant
    from tuner.normative import load_curve
    from tuner.rules import TargetSet
    from tuner.state_registry import state_kind

    kind = state_kind(target)
    targets = Targets.of(load_curve("adult_natural"))
    plant = SimPlant(patient, seed=seed)
    plant.apply(ImpedanceParams.from_array(params))
    out: list[bool] = []
    try:
        plant.walk(1)
        for _ in range(updates):
            obs = observe(plant.walk(CYCLES_PER_UPDATE), targets, timing="stance_swing")
            out.append(
                obs is not None
                and all(kind.in_target(obs.reading(i), TargetSet()) for i in range(4))
            )
    except PlantFaultError:
        return None
    return out


def rule_row(row: dict[str, Any], updates: int = UPDATES, seeds: int = SEEDS) -> dict[str, Any]:
    """row (a reach_labels row) with `reachable` by the session's success rule."""
    from tuner.rules import is_success

    out = {**row, "global_reachable": bool(row["reachable"]), "rule_updates": updates,
           "rule_seeds": seeds, "rule_in_target": []}  # fmt: skip
    if not row["reachable"]:
        return out
    params = np.asarray(row["best_params"], dtype=np.float64)
    ok = False
    for k in range(seeds):
        hits = updates_in_target(row["patient"], params, row.get("target", "time"), updates,
                                 PLANT_SEED + k)  # fmt: skip
        out["rule_in_target"].append(None if hits is None else sum(hits))
        ok = ok or (hits is not None and any(is_success(hits[: j + 1]) for j in range(len(hits))))
    out["reachable"] = ok
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.reach_rule", description=__doc__.split("\n")[0]
    )
    p.add_argument("--labels", type=Path, required=True, help="a reach_labels file")
    p.add_argument("--out", type=Path, required=True, help="the labels file to write")
    p.add_argument("--updates", type=int, default=UPDATES, help=f"updates per walk ({UPDATES})")
    p.add_argument("--seeds", type=int, default=SEEDS, help=f"plant seeds ({SEEDS})")
    a = p.parse_args(argv)
    if a.updates < 10 or a.seeds < 1:
        p.error("--updates must be at least 10 (the success rule's window), --seeds at least 1")
    rows = [json.loads(line) for line in a.labels.read_text().splitlines() if line.strip()]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    with a.out.open("w") as fh:
        for row in rows:
            r = rule_row(row, a.updates, a.seeds)
            fh.write(json.dumps(r) + "\n")
            brief = ("patient", "target", "global_reachable", "reachable", "rule_in_target")
            print(json.dumps({k: r[k] for k in brief}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
