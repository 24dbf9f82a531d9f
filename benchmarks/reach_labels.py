"""Reachability labels from a global search: is there an in-target set for a patient at all?

`python -m benchmarks.reach_labels --out FILE [--budget N] [--seed S] [--cohort REPORT]
[--target time|harmonic] [NAME ...]` labels each patient (any sim.patients.get_patient name;
--cohort adds the patients of a `python -m app cohort` JSON report) and appends one JSON line
per patient to FILE (default benchmarks/results/reach_labels.jsonl); a patient already in
FILE for the same target is skipped, so an interrupted run resumes (one file may hold both
targets' rows).

The search is CMA-ES (the `cma` package) on the score, the evaluation and the fresh check of
benchmarks.harmonic_reachable (the functions its Powell search uses): the 12 parameters as
fractions [0, 1] of their ranges, each evaluation walks 1 + CYCLES cycles on one continuous
sim plant. Restarts: one
from START_PARAMS, then two from random walkable sets (research.cohort.random_feasible_impedance,
seeded by --seed and the restart); popsize POPSIZE, sigma0 SIGMA0, at most --budget
evaluations per restart. A restart stops at score 0 (every phase inside the margin); its best
set is then walked afresh (a new plant seed, 2 CYCLES cycles) and the patient is labelled
reachable when every phase is in the target set there (time: |peak| <= 1.5 deg,
|timing| <= 3 %; harmonic: RMS z <= 1, its score 0 below HARMONIC_MARGIN); the remaining
restarts are skipped. Unreachable means no restart's best set passed: the count of
unreachable patients is an upper bound, since the search is finite. Deterministic given
--seed.

Row fields: patient, target, reachable, borderline (reachable by the fresh check although the
search's best score stayed above 0, outside the margin: a noisy pass, near the target set's
edge), best_score, evaluations (all restarts), budget, seed, best_params (4 x 3, the phases'
K Nm/deg, theta_e deg, C Nm s/deg) and, for the time target, best_errors (per phase [peak
error deg, timing error %] on the fresh walk) and at_bounds; and restarts (per restart:
start, best_score, evaluations, fresh_ok).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.harmonic_reachable import (
    Evaluator,
    at_bounds,
    errors_row,
    fresh_cycles,
    fresh_errors,
    in_target,
    rms_z_score,
    time_score,
)
from benchmarks.research.cohort_labels import load_labels

RESULTS = Path(__file__).parent / "results"
POPSIZE = 12
SIGMA0 = 0.2
"""Initial CMA-ES step, as a fraction of every parameter's range."""
BUDGET = 900
"""Default evaluations per restart (three restarts: at most 2,700 per patient)."""
RANDOM_RESTARTS = 2
HARMONIC_MARGIN = 0.9
"""RMS z below which the harmonic score is 0: inside the band (RMS z <= 1) with a margin for
the stride-to-stride noise of a 4-cycle evaluation (as harmonic_reachable.TIME_MARGIN)."""


def harmonic_score(cs: Sequence[Any]) -> float:
    """The band's score: RMS z of the mean profile above HARMONIC_MARGIN (0 inside it)."""
    return max(rms_z_score(cs) - HARMONIC_MARGIN, 0.0)


def _cma_search(f: Evaluator, v0: np.ndarray, budget: int, seed: int) -> tuple[float, np.ndarray]:
    """One CMA-ES run from v0; (best score, best v)."""
    import cma

    opts = {"bounds": [0.0, 1.0], "popsize": POPSIZE, "maxfevals": budget, "seed": seed,
            "ftarget": 0.0, "verbose": -9, "tolfun": 1e-6}  # fmt: skip
    es = cma.CMAEvolutionStrategy(np.clip(v0, 0.0, 1.0), SIGMA0, opts)
    n0 = f.n
    best, best_v = f(v0), np.asarray(v0, dtype=np.float64)
    while best > 0.0 and not es.stop() and f.n - n0 + POPSIZE <= budget:
        xs = es.ask()
        ys = [f(np.asarray(x)) for x in xs]
        es.tell(xs, ys)
        i = int(np.argmin(ys))
        if ys[i] < best:
            best, best_v = float(ys[i]), np.asarray(xs[i], dtype=np.float64)
    return best, best_v


def _starts(patient: str, f: Evaluator, seed: int) -> list[tuple[str, Callable[[], np.ndarray]]]:
    """(label, lazy start point) per restart: START, then random walkable sets."""
    from benchmarks.research.cohort import random_feasible_impedance
    from plant.types import ImpedanceParams

    def walkable(k: int) -> np.ndarray:
        m, _ = random_feasible_impedance(
            patient, int(np.random.default_rng([seed, k]).integers(2**31))
        )
        return f.v_of(ImpedanceParams.from_mapping(m).to_array())

    out: list[tuple[str, Callable[[], np.ndarray]]] = [("start", lambda: f.v_start)]
    out += [(f"walkable_{k}", lambda k=k: walkable(k)) for k in range(1, RANDOM_RESTARTS + 1)]
    return out


def label(
    patient: str, budget: int = BUDGET, seed: int = 0, target: str = "time"
) -> dict[str, Any]:
    """The reachability label of one patient (see the module docstring)."""
    if target not in ("time", "harmonic"):
        raise ValueError(f"target {target!r}: use time or harmonic")
    if budget < POPSIZE + 1:
        raise ValueError(
            f"budget {budget}: use at least {POPSIZE + 1} (the start set and one generation)"
        )
    f = Evaluator(patient, time_score if target == "time" else harmonic_score)
    best: tuple[float, np.ndarray] = (np.inf, f.v_start)
    restarts: list[dict[str, Any]] = []
    reached = False
    for k, (name, v0) in enumerate(_starts(patient, f, seed)):
        n0 = f.n
        s, v = _cma_search(f, v0(), budget, seed * 10 + k + 1)
        params = f.params_of(v)
        if target == "time":
            e = fresh_errors(patient, params)
            ok = e is not None and in_target(e)
        else:
            cs = fresh_cycles(patient, params)
            ok = bool(cs) and rms_z_score(cs or []) <= 1.0
        restarts.append({"start": name, "best_score": round(s, 4), "evaluations": f.n - n0,
                         "fresh_ok": ok})  # fmt: skip
        if ok or s < best[0]:
            best = (s, v)
        if ok:
            reached = True
            break
    params = f.params_of(best[1])
    row: dict[str, Any] = {
        "patient": patient, "target": target, "reachable": reached,
        "borderline": reached and best[0] > 0.0, "best_score": round(best[0], 4),
        "evaluations": f.n, "budget": budget, "seed": seed,
        "best_params": params.tolist(),
    }  # fmt: skip
    if target == "time":
        e = fresh_errors(patient, params)
        row["best_errors"] = errors_row(e) if e is not None else None
        row["at_bounds"] = at_bounds(params)
    row["restarts"] = restarts
    return row


def _patients(names: Sequence[str], cohort: Path | None) -> list[str]:
    out = list(names)
    if cohort is not None:
        out += [p["name"] for p in json.loads(cohort.read_text())["cohort"]["patients"]]
    return list(dict.fromkeys(out))


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.reach_labels", description=__doc__.split("\n")[0]
    )
    p.add_argument("names", nargs="*", help="patient names (gen0_3, default, ...)")
    p.add_argument("--cohort", type=Path, default=None, help="add the patients of a cohort report")
    p.add_argument("--out", type=Path, default=RESULTS / "reach_labels.jsonl", help="labels file")
    p.add_argument("--budget", type=int, default=BUDGET, help=f"evaluations per restart ({BUDGET})")
    p.add_argument("--seed", type=int, default=0, help="CMA-ES and restart seed (0)")
    p.add_argument("--target", choices=("time", "harmonic"), default="time")
    a = p.parse_args(argv)
    names = _patients(a.names, a.cohort)
    if not names:
        p.error("name at least one patient, or give --cohort REPORT")
    done = load_labels(a.out, a.target) if a.out.exists() else {}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for name in names:
        if name in done:
            continue
        row = label(name, a.budget, a.seed, a.target)
        with a.out.open("a") as fh:
            fh.write(json.dumps(row) + "\n")
        brief = ("patient", "reachable", "best_score", "evaluations")
        print(json.dumps({k: row[k] for k in brief}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
