"""The cohort runner: the PICE paper's protocols over a validated virtual cohort, in parallel.

`python -m app cohort --patients N --seed S --arms random,loo[,pooled]
--initial-impedance start|random --workers W --json FILE [--ray ADDRESS] [--features F]
[--variant NAME]` (a named tuning variant of benchmarks.research.variants; "product" by default)

Protocols (Li et al. 2022; docs/research/tuning.md):

- **Table II** (always): one block per patient. Each block has one initial impedance
  (START_PARAMS, or a random feasible one: START +- 25 % of each parameter's range, accepted
  when an 8-cycle level walk has no fall, at most one flagged cycle and every peak error
  within 10 deg) and runs every arm from it with the same session seed:
  ``random`` (random initial policy), ``loo`` (policy pre-trained offline on the random-arm
  samples of every *other* patient: a patient's own data never trains their own test),
  ``pooled`` (pre-trained on all patients, own data included: the optimistic baseline) and
  ``twin`` (the session option "start from a virtual twin", app.session.twin: the patient
  record holds only mass, height, side and cadence, so the twin never sees the hidden
  fields; it starts from the block's initial impedance and random initial policies, which
  the twin's set and policy then replace).
- **Fig. 4b** (--fig4b P): offline-only policies (no online update ever) trained on 15, 45,
  75, 105 or 135 samples drawn from the other patients' data, deployed on the first P
  patients; reported: phases that reached success, and session success.
- **Fig. 8** (--fig8 P): the level-trained leave-one-out policy deployed on ramp ascent and
  descent (5 deg) for the first P patients, from START_PARAMS; reported: success, and
  success without any online policy update.

A trial is one full sim session (app.session, 4 cycles per update, at most --max-updates)
run in a fresh temporary store inside a worker. Every task is a pure function of its JSON
description, so results are identical with 1 or W local processes or on Ray; completed
tasks are appended to FILE.partial.jsonl, and a rerun with the same arguments resumes from
it. Outputs: FILE (JSON: config, cohort, trials, summary, table2, fig4b, fig8), FILE with
.md (tables) and .png plots next to it. Every trial also carries the normative-band error
of its final knee profile (final_profile_error), whatever the state kind, and the summary
its medians per arm.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.demo import Trial, run_trial
from app.pretrain import pretrain, train_phases
from app.session.manager import SessionManager
from app.session.variant import PRODUCT, TuningVariant
from benchmarks.research.cohort_labels import GROUPS, load_labels, split_summaries
from plant.types import PHASES
from tuner.pice import Transitions
from tuner.state_registry import STATE_KINDS

ARMS = ("random", "loo", "pooled", "twin")
TWIN = {"evaluations": 360, "ensemble": 3, "pretrain": True}
"""The twin search of a `twin` trial (app.session.twin; the product defaults)."""
FIG4B_SAMPLES = (15, 45, 75, 105, 135)
RANDOM_START_FRACTION = 0.25
"""Half-width of the random initial impedance around START, as a fraction of each range."""
FEASIBLE_TRIES = 20
Task = dict[str, Any]


# -------------------------------------------------------------------- the session API
def compare_starts(
    manager: SessionManager,
    presets: list[str],
    seed: int = 0,
    max_updates: int = 135,
    leave_one_out: bool = True,
) -> dict[str, Any]:
    """Collect one random-policy session per patient, then per patient random vs pre-trained.

    Pre-training is leave-one-out by default: patient i's pre-trained session starts from a
    policy trained on the collection sessions of every other patient. A phase the
    pre-training refused (app.pretrain.train_phases: uncertified or on the ball edge) starts
    from a random policy, as in the cohort runner.
    """
    collect = [
        run_trial(manager, p, seed + 1000 + i, "random", max_updates=max_updates)
        for i, p in enumerate(presets)
    ]
    pooled = None if leave_one_out else _pretrain_sessions(manager, [t.session_id for t in collect])
    random_trials, pre_trials = [], []
    for i, p in enumerate(presets):
        pid = pooled or _pretrain_sessions(
            manager, [t.session_id for j, t in enumerate(collect) if j != i]
        )
        random_trials.append(run_trial(manager, p, seed + i, "random", max_updates=max_updates))
        trained = manager.store.get_policy(pid)["data"].get("phases") or {}
        starts = {q: ("pretrained" if q in trained else "random") for q in PHASES}
        pre_trials.append(
            run_trial(manager, p, seed + i, "pretrained", pid, max_updates, phase_starts=starts)
        )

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
        "presets": presets,
        "leave_one_out": leave_one_out,
        "collection": [asdict(t) for t in collect],
        "random": stats(random_trials),
        "pretrained": stats(pre_trials),
    }


def _pretrain_sessions(manager: SessionManager, session_ids: list[str]) -> str:
    return pretrain(manager.store, {"session_ids": session_ids, "mode": "level", "name": "cohort"})


# ------------------------------------------------------------------------- tasks
def run_task(task: Task) -> dict[str, Any]:
    """Run one task (a JSON-safe dict) in this process; a pure function of the task."""
    kind = task["kind"]
    if kind == "validate":
        return _validate_task(task)
    if kind == "initial":
        return _initial_task(task)
    if kind == "trial":
        return _trial_task(task)
    raise ValueError(f"unknown task kind {kind!r}")


def _validate_task(task: Task) -> dict[str, Any]:
    from benchmarks.research.population import validate
    from sim.patients import generate_patient

    v = validate(generate_patient(task["seed"], task["index"]), cycles=task["cycles"])
    return {
        "name": v.patient.name,
        "index": task["index"],
        "ok": v.ok,
        "reason": v.reason,
        "patient": asdict(v.patient),
        "speed_m_s": _num(v.speed_m_s),
        "cadence_steps_per_min": _num(v.cadence_steps_per_min),
        "stride_cv": _num(v.stride_cv),
        "start_error_deg": list(v.start_error_deg),
    }


def _num(v: float) -> float | None:
    return None if not np.isfinite(v) else round(float(v), 4)


def random_feasible_impedance(
    patient: str, seed: int, tries: int = FEASIBLE_TRIES
) -> tuple[dict[str, dict[str, float]], int]:
    """A random initial impedance that walks (START +- 25 % of each range; see module doc).

    Returns (parameters as a mapping, draws needed); START_PARAMS with draws = -1 when none of
    `tries` draws was feasible.
    """
    from plant.types import ImpedanceParams, PlantFaultError
    from sim.normative import TARGET_PEAK_DEG
    from sim.params import DEFAULT_BOUNDS, START_PARAMS
    from sim.patients import get_patient
    from sim.peaks import mean_peaks
    from sim.plant import SimPlant

    lo, hi = DEFAULT_BOUNDS.arrays()
    start = START_PARAMS.to_array()
    rng = np.random.default_rng([seed, 99])
    person = get_patient(patient)
    for n in range(1, tries + 1):
        cand = np.clip(start + rng.uniform(-1, 1, start.shape) * RANDOM_START_FRACTION * (hi - lo),
                       lo, hi)  # fmt: skip
        params = ImpedanceParams.from_array(np.round(cand, 4))
        plant = SimPlant(person, seed=seed)
        plant.apply(params)
        try:
            cycles = plant.walk(8)
        except PlantFaultError:  # fell five times in a row: not feasible
            continue
        ang, _ = mean_peaks(cycles)
        flagged = sum(not c.ok for c in cycles)
        if plant.falls == 0 and flagged <= 1 and np.all(np.abs(ang - TARGET_PEAK_DEG) <= 10.0):
            return params.to_mapping(), n
    return START_PARAMS.to_mapping(), -1


def _initial_task(task: Task) -> dict[str, Any]:
    params, draws = random_feasible_impedance(task["patient"], task["seed"])
    return {"params": params, "draws": draws}


def _store_policy(manager: SessionManager, phases: dict[str, Any]) -> str:
    from app.pretrain import store_policy

    return store_policy(manager.store, phases, {"name": "cohort", "algorithm": "pice"})


def _trial_task(task: Task) -> dict[str, Any]:
    from app.bus import Bus
    from app.storage.store import Store

    with tempfile.TemporaryDirectory(prefix="kneetune-cohort-") as d:
        store = Store(Path(d) / "trial.db")
        manager = SessionManager(store, Bus(history=10))
        try:
            policy = task.get("policy") or {}
            pid = _store_policy(manager, policy) if policy else None
            starts = {p: ("pretrained" if p in policy else "random") for p in PHASES}
            t = run_trial(
                manager,
                task["patient"],
                task["session_seed"],
                "pretrained" if policy else "random",
                pid,
                task["max_updates"],
                task["mode"],
                task["initial"],
                task["features"],
                task.get("online", True),
                starts,
                task.get("spec_options"),
                task.get("record"),
                _variant(task.get("variant", "product")),
            )
            return _trial_result(store, t, task, starts)
        finally:
            manager.shutdown()
            store.close()


def _trial_result(store: Any, t: Trial, task: Task, starts: dict[str, str]) -> dict[str, Any]:
    ups = store.list_updates(t.session_id)
    first: dict[str, int | None] = dict.fromkeys(PHASES)
    for u in ups:
        for p, v in u["phases"].items():
            if first[p] is None and v["status"] == "success":
                first[p] = int(u["update_index"])
    by_phase = {p: int(v["policy_updates"]) for p, v in ups[-1]["phases"].items()} if ups else {}
    eng = store.engine_state(t.session_id) or {"phases": {}}
    learners = {p: (v.get("learner") or {}) for p, v in eng["phases"].items()}
    events = store.list_events(t.session_id)
    out: dict[str, Any] = {
        "patient": task["patient"],
        "index": task["index"],
        "arm": task["arm"],
        "mode": task["mode"],
        "protocol": task["protocol"],
        "samples_trained": task.get("samples_trained"),
        "state": t.state,
        "success": t.success,
        "updates": t.updates,
        "policy_updates": t.policy_updates,
        "policy_updates_by_phase": by_phase,
        "phases_policy_updated": [p for p in PHASES if by_phase.get(p, 0) > 0],
        "first_success_update": first,
        "initial_policy": starts,
        "refused_updates": sum(int(v.get("refused_updates", 0)) for v in learners.values()),
        "refused_uncertified": sum(int(v.get("refused_uncertified", 0)) for v in learners.values()),
        "vetoed_stops": sum(int(v.get("vetoed_stops", 0)) for v in learners.values()),
        "safety_resets": sum(e["kind"] == "safety_reset" for e in events),
        "final_error": {
            p: [round(v["peak_error_deg"], 2), round(v["time_error_pct"], 2)]
            for p, v in (ups[-1]["phases"].items() if ups else ())
        },
    }
    out.update(trial_outcome(t.success, events))
    out["final_profile"] = final_profile_error(store, t.session_id)
    tail = ups[-30:]
    out["last30_out_of_target"] = {
        p: {
            "peak": sum(abs(u["phases"][p]["peak_error_deg"]) > 1.5 for u in tail),
            "timing": sum(abs(u["phases"][p]["time_error_pct"]) > 3.0 for u in tail),
        }
        for p in PHASES
    }
    if task.get("keep_samples"):
        out["samples"] = {
            p: [
                [r["x"], r["u"], r["g"], r["x_next"]]
                for r in store.list_samples(t.session_id, phase=p, usable_only=True)
                if r["features"] == task["features"]
            ]
            for p in PHASES
        }
    return out


def trial_outcome(success: bool, events: list[dict[str, Any]]) -> dict[str, Any]:
    """`outcome` of a trial: "succeeded", "unreachable" (not succeeded, and the session said
    which target feature is out of reach: app.session.reach) or "failed". An unreachable
    trial also gets `diagnosed_at_update` and `unreachable` ({phase, feature, target,
    achievable}: timing in % of the cycle, peaks in deg) and `unreachable_cause` (tuner.reach's
    cause kind). A trial that succeeded after an
    out-of-reach diagnosis keeps "succeeded" and gets `false_unreachable_at_update`: the
    diagnosis was wrong, and the cohort summary counts it."""
    found = next((e for e in events if e["kind"] == "out_of_reach"), None)
    if success:
        out: dict[str, Any] = {"outcome": "succeeded"}
        if found is not None:
            out["false_unreachable_at_update"] = int(found["update_index"])
        return out
    if found is None:
        return {"outcome": "failed"}
    d = found["details"]
    return {
        "outcome": "unreachable",
        "diagnosed_at_update": int(d["diagnosed_at_update"]),
        "unreachable_cause": d["cause"],
        "unreachable": [
            {k: b[k] for k in ("phase", "feature", "target", "achievable")}
            for b in d["unreachable"]
        ],
    }


def final_profile_error(store: Any, session_id: str) -> dict[str, Any] | None:
    """Normative-band error of the final knee profile: the mean of the last update's
    unflagged cycles (all its cycles when every one is flagged) on 0..100 % of the cycle,
    against the session's target curve (research.whole_cycle.profile_band_error: rms_deg,
    rms_z, out_of_band_frac), whatever the state kind; None without cycles."""
    from benchmarks.research.whole_cycle import profile_band_error
    from tuner.harmonic import mean_profile
    from tuner.normative import load_curve

    rows = store.list_cycles(session_id)
    if not rows:
        return None
    last = max(r["update_index"] for r in rows)
    rows = [r for r in rows if r["update_index"] == last]
    rows = [r for r in rows if not r["flags"]] or rows
    curve = load_curve(store.get_session(session_id)["spec"].get("target_curve", "adult_natural"))
    prof = mean_profile([(r["knee_angle_deg"], r["t_s"], r["duration_s"]) for r in rows])
    err = profile_band_error(prof, curve)
    return {"update": int(last), "cycles": len(rows), **{k: round(v, 4) for k, v in err.items()}}


# --------------------------------------------------------------------- executors
def _key(task: Task) -> str:
    """The task's checkpoint key: its fields, with the policy (large) as a digest, so that a
    rerun whose pre-training now gives other policies runs those trials again."""
    key = {k: v for k, v in task.items() if k != "policy"}
    if task.get("policy") is not None:
        blob = json.dumps(task["policy"], sort_keys=True).encode()
        key["policy_sha256"] = hashlib.sha256(blob).hexdigest()[:16]
    return json.dumps(key, sort_keys=True)


class Executor:
    """Maps tasks to results with a local process pool, in-process, or on Ray."""

    def __init__(self, workers: int = 1, ray_address: str | None = None) -> None:
        self.workers = max(1, int(workers))
        self.ray_address = ray_address
        self._pool: Any = None
        self._ray: Any = None

    def __enter__(self) -> Executor:
        if self.ray_address:
            import ray

            if not ray.is_initialized():
                if self.ray_address == "local":
                    ray.init(num_cpus=self.workers, include_dashboard=False,
                             log_to_driver=False)  # fmt: skip
                else:  # the cluster's workers must be able to import this project
                    ray.init(address=self.ray_address, log_to_driver=False)
            self._ray = ray.remote(run_task)
        elif self.workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        if self._ray is not None:
            import ray

            ray.shutdown()

    def map(self, tasks: list[Task]) -> Iterator[tuple[int, dict[str, Any]]]:
        """(position, result) pairs in completion order."""
        if self._ray is not None:
            import ray

            refs = {self._ray.remote(t): i for i, t in enumerate(tasks)}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for r in done:
                    yield refs[r], ray.get(r)
        elif self._pool is not None:
            from concurrent.futures import as_completed

            futs = {self._pool.submit(run_task, t): i for i, t in enumerate(tasks)}
            for f in as_completed(futs):
                yield futs[f], f.result()
        else:
            for i, t in enumerate(tasks):
                yield i, run_task(t)


def _variant(name: str) -> TuningVariant:
    """The named tuning variant (benchmarks.research.variants; "product" needs no lookup)."""
    if name == PRODUCT.name:
        return PRODUCT
    from benchmarks.research.variants import VARIANTS

    if name not in VARIANTS:
        raise ValueError(f"variant {name!r}: use one of {', '.join(VARIANTS)}")
    return VARIANTS[name]


# --------------------------------------------------------------------------- runner
@dataclass
class CohortConfig:
    """What a cohort run does (the CLI arguments)."""

    patients: int = 48
    seed: int = 0
    arms: tuple[str, ...] = ("random", "loo")
    initial_impedance: str = "random"
    workers: int = 1
    ray: str | None = None
    features: str = "time"
    max_updates: int = 135
    fig4b: int = 0
    fig8: int = 0
    validation_cycles: int = 20
    progress: bool = True
    spec_options: dict[str, Any] = field(default_factory=dict)
    variant: str = "product"
    """The tuning variant of every trial (benchmarks.research.variants)."""
    labels: str | None = None
    """A reachability labels file (research.cohort_labels): the report splits reachable and
    unreachable patients (report["by_reach"])."""

    def __post_init__(self) -> None:
        bad = [a for a in self.arms if a not in ARMS]
        if bad or "random" not in self.arms:
            raise ValueError(f"arms {self.arms}: use random plus any of {ARMS[1:]}")
        if self.initial_impedance not in ("start", "random"):
            raise ValueError("initial_impedance must be start or random")
        if self.features not in STATE_KINDS:
            raise ValueError(f"features must be one of {', '.join(STATE_KINDS)}")
        if self.patients < 2:
            raise ValueError("a cohort needs at least 2 patients (leave-one-out)")
        if self.labels is not None:
            load_labels(Path(self.labels))  # a bad file fails before any trial runs
        _variant(self.variant)  # an unknown name fails before any trial runs


@dataclass
class _Checkpoint:
    path: Path | None
    done: dict[str, dict[str, Any]] = field(default_factory=dict)

    def load(self) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.path.exists():
            return
        for line in self.path.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                self.done[row["key"]] = row["result"]

    def add(self, key: str, result: dict[str, Any]) -> None:
        self.done[key] = result
        if self.path is not None:
            with self.path.open("a") as f:
                f.write(json.dumps({"key": key, "result": result}) + "\n")


class CohortRun:
    """One run of the protocols (see the module docstring); run() returns the report dict."""

    def __init__(self, cfg: CohortConfig, checkpoint: Path | None = None) -> None:
        self.cfg = cfg
        self.ckpt = _Checkpoint(checkpoint)
        self.ckpt.load()
        self.executor = Executor(cfg.workers, cfg.ray)

    def _run(self, tasks: list[Task], label: str) -> list[dict[str, Any]]:
        keys = [_key(t) for t in tasks]
        todo = [i for i, k in enumerate(keys) if k not in self.ckpt.done]
        bar: Any = None
        if self.cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=label, unit="task")
        for j, res in self.executor.map([tasks[i] for i in todo]):
            self.ckpt.add(keys[todo[j]], res)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        return [self.ckpt.done[k] for k in keys]

    def _cohort(self) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        c = self.cfg
        accepted: list[dict[str, Any]] = []
        rejected: list[dict[str, Any]] = []
        start = 0
        while len(accepted) < c.patients and start < 4 * c.patients + 20:
            n = c.patients - len(accepted) + max(2, (c.patients - len(accepted)) // 2)
            tasks = [{"kind": "validate", "seed": c.seed, "index": i, "cycles": c.validation_cycles}
                     for i in range(start, start + n)]  # fmt: skip
            for v in self._run(tasks, "validate"):
                if v["ok"] and len(accepted) < c.patients:
                    accepted.append(v)
                elif not v["ok"]:
                    rejected.append(v)
            start += n
        return accepted, rejected

    def _session_seed(self, index: int) -> int:
        return int(np.random.default_rng([self.cfg.seed, index, 7]).integers(2**31))

    def _trial(self, p: dict[str, Any], arm: str, protocol: str, initial: Any, **kw: Any) -> Task:
        c = self.cfg
        return {
            "kind": "trial",
            "protocol": protocol,
            "patient": p["name"],
            "index": p["index"],
            "arm": arm,
            "mode": kw.pop("mode", "level"),
            "session_seed": self._session_seed(p["index"]),
            "initial": initial,
            "max_updates": c.max_updates,
            "features": c.features,
            # twin={...} is the twin arm's (_twin_trial), never the other arms' option
            **({"spec_options": opts} if (opts := _without_twin(c.spec_options)) else {}),
            **({"variant": c.variant} if c.variant != "product" else {}),
            **kw,
        }

    def run(self) -> dict[str, Any]:
        c = self.cfg
        t0 = time.perf_counter()
        with self.executor:
            patients, rejected = self._cohort()
            if c.initial_impedance == "random":
                tasks = [{"kind": "initial", "patient": p["name"],
                          "seed": self._session_seed(p["index"])} for p in patients]  # fmt: skip
                initials = self._run(tasks, "initial impedance")
            else:
                from sim.params import START_PARAMS

                initials = [{"params": START_PARAMS.to_mapping(), "draws": 0} for _ in patients]
            rnd = self._run(
                [self._trial(p, "random", "table2", ini["params"], keep_samples=True)
                 for p, ini in zip(patients, initials, strict=True)],
                "random arm",
            )  # fmt: skip
            pools = [_transitions(r["samples"]) for r in rnd]
            policies: dict[str, list[dict[str, Any]]] = {}
            refused: dict[str, list[dict[str, str]]] = {}
            if "loo" in c.arms or c.fig4b or c.fig8:
                loo = [train_phases(_concat(pools, skip=i), c.features) for i in range(len(rnd))]
                policies["loo"] = [ph for ph, _ in loo]
                refused["loo"] = [rf for _, rf in loo]
            if "pooled" in c.arms:
                ph, rf = train_phases(_concat(pools, skip=None), c.features)
                policies["pooled"] = [ph] * len(rnd)
                refused["pooled"] = [rf] * len(rnd)
            trials = {"random": rnd}
            if "twin" in c.arms:
                trials["twin"] = self._run(
                    [self._twin_trial(p, ini["params"]) for p, ini in zip(patients, initials,
                                                                         strict=True)],
                    "twin arm",
                )  # fmt: skip
            for arm in [a for a in c.arms if a not in ("random", "twin")]:
                trials[arm] = self._run(
                    [self._trial(p, arm, "table2", ini["params"], policy=pol)
                     for p, ini, pol in zip(patients, initials, policies[arm], strict=True)],
                    f"{arm} arm",
                )  # fmt: skip
            fig4b = self._fig4b(patients, initials, pools) if c.fig4b else []
            fig8 = self._fig8(patients, policies["loo"]) if c.fig8 else []
        wall = time.perf_counter() - t0
        all_trials = [_public(t) for arm in trials.values() for t in arm]
        return {
            "config": asdict(c),
            "cohort": {"patients": patients, "rejected": rejected},
            "initial_impedance": [
                {"patient": p["name"], **ini} for p, ini in zip(patients, initials, strict=True)
            ],
            "refused_policies": refused,
            "trials": all_trials,
            "summary": {arm: summarise(ts, c.max_updates) for arm, ts in trials.items()},
            **self._by_reach(trials),
            "table2": table2(trials),
            "fig4b": fig4b_summary(fig4b),
            "fig4b_trials": [_public(t) for t in fig4b],
            "fig8": fig8_summary(fig8),
            "fig8_trials": [_public(t) for t in fig8],
            "wall_s": round(wall, 1),
            "trials_per_min": round(
                60.0 * (sum(len(v) for v in trials.values()) + len(fig4b) + len(fig8)) / wall, 2
            ),
        }

    def _twin_trial(self, p: dict[str, Any], initial: Any) -> Task:
        """The `twin` arm: a random initial policy from the block's initial impedance, the
        session created with a virtual twin (app.session.twin) that knows only the record
        fields (mass, height, side, cadence), never the hidden ones."""
        from app.session.simbody import BODY_FIELDS

        record = {k: p["patient"][k] for k in BODY_FIELDS}
        given = self.cfg.spec_options.get("twin") or {}  # --spec twin={...} overrides TWIN
        opts = {**self.cfg.spec_options, "twin": {**TWIN, **given}}
        return self._trial(p, "twin", "table2", initial, record=record, spec_options=opts)

    def _by_reach(self, trials: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
        """{"by_reach": split summaries} with a labels file, else {}."""
        c = self.cfg
        if c.labels is None:
            return {}
        split = split_summaries(
            trials, load_labels(Path(c.labels), c.features), lambda ts: summarise(ts, c.max_updates)
        )
        return {"by_reach": split}

    def _fig4b(
        self, patients: list[dict[str, Any]], initials: list[dict[str, Any]],
        pools: list[dict[str, Transitions]],
    ) -> list[dict[str, Any]]:  # fmt: skip
        tasks = []
        for i, (p, ini) in enumerate(list(zip(patients, initials, strict=True))[: self.cfg.fig4b]):
            others = _concat(pools, skip=i)
            for n in FIG4B_SAMPLES:
                rng = np.random.default_rng([self.cfg.seed, p["index"], n])
                sub = {ph: _subset(d, n, rng) for ph, d in others.items()}
                pol, _ = train_phases(sub, self.cfg.features)
                tasks.append(self._trial(p, "offline", "fig4b", ini["params"], policy=pol,
                                         online=False, samples_trained=n))  # fmt: skip
        return self._run(tasks, "fig4b offline-only")

    def _fig8(self, patients: list[dict[str, Any]], loo: list[dict[str, Any]]) -> list[Any]:
        from sim.params import START_PARAMS

        tasks = [
            self._trial(p, "loo", "fig8", START_PARAMS.to_mapping(), policy=pol, mode=mode)
            for p, pol in list(zip(patients, loo, strict=True))[: self.cfg.fig8]
            for mode in ("ramp_up", "ramp_down")
        ]
        return self._run(tasks, "fig8 ramps")


def _without_twin(options: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in options.items() if k != "twin"}


def _transitions(samples: dict[str, list[Any]]) -> dict[str, Transitions]:
    out = {}
    for p, rows in samples.items():
        if rows:
            out[p] = Transitions(
                np.array([r[0] for r in rows], dtype=np.float64),
                np.array([r[1] for r in rows], dtype=np.float64),
                np.array([r[2] for r in rows], dtype=np.float64),
                np.array([r[3] for r in rows], dtype=np.float64),
            )
    return out


def _concat(pools: list[dict[str, Transitions]], skip: int | None) -> dict[str, Transitions]:
    out: dict[str, Transitions] = {}
    for p in PHASES:
        parts = [d[p] for j, d in enumerate(pools) if j != skip and p in d]
        if parts and sum(len(t) for t in parts) >= 15:
            out[p] = Transitions(*(np.concatenate([getattr(t, k) for t in parts])
                                   for k in ("x", "u", "g", "x_next")))  # fmt: skip
    return out


def _subset(d: Transitions, n: int, rng: np.random.Generator) -> Transitions:
    idx = np.sort(rng.choice(len(d), size=min(n, len(d)), replace=False))
    return Transitions(d.x[idx], d.u[idx], d.g[idx], d.x_next[idx])


def _public(t: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in t.items() if k != "samples"}


# -------------------------------------------------------------------------- summaries
def summarise(trials: list[dict[str, Any]], limit: int = 135) -> dict[str, Any]:
    """success_rate, median/mean updates (a failure counts as the limit: censored), n, and
    phases that needed online policy updates (mean per trial)."""
    if not trials:
        return {"success_rate": None, "median_updates": None, "mean_updates": None, "n": 0}
    ups = [t["updates"] if t["success"] else limit for t in trials]
    ok = [t for t in trials if t["success"]]
    return {
        "success_rate": round(len(ok) / len(trials), 4),
        "median_updates": float(statistics.median(ups)),
        "mean_updates": round(statistics.fmean(ups), 2),
        "n": len(trials),
        "phases_needing_policy_updates": round(
            statistics.fmean(len(t["phases_policy_updated"]) for t in trials), 3
        ),
        "success_without_policy_updates": sum(
            t["success"] and t["policy_updates"] == 0 for t in trials
        ),
        "policy_updates_mean": round(statistics.fmean(t["policy_updates"] for t in trials), 2),
        "safety_resets_mean": round(statistics.fmean(t["safety_resets"] for t in trials), 2),
        # out of reach said (app.session.reach), and said wrongly (the trial then succeeded)
        "unreachable": sum(t.get("outcome") == "unreachable" for t in trials),
        "false_unreachable": sum("false_unreachable_at_update" in t for t in trials),
        **_profile_medians(trials),
    }


PROFILE_KEYS = ("rms_deg", "rms_z", "out_of_band_frac")


def _profile_medians(trials: list[dict[str, Any]]) -> dict[str, float | None]:
    """Medians over the trials of the final profile's band errors (final_profile_error):
    final_rms_deg_median, final_rms_z_median, final_out_of_band_frac_median."""
    fp = [t["final_profile"] for t in trials if t.get("final_profile")]
    return {
        f"final_{k}_median": round(float(statistics.median(f[k] for f in fp)), 4) if fp else None
        for k in PROFILE_KEYS
    }


def table2(trials: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per block (patient): phases (1-4 = STF, STE, SWF, SWE) that needed policy updates
    and updates to success per arm (as Table II of the paper)."""
    rows = []
    for i, r in enumerate(trials["random"]):
        row: dict[str, Any] = {"block": i + 1, "patient": r["patient"]}
        for arm, ts in trials.items():
            t = ts[i]
            row[f"{arm}_phases"] = [PHASES.index(p) + 1 for p in t["phases_policy_updated"]]
            row[f"{arm}_updates"] = t["updates"]
            row[f"{arm}_success"] = t["success"]
        rows.append(row)
    return rows


def fig4b_summary(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for n in FIG4B_SAMPLES:
        ts = [t for t in trials if t["samples_trained"] == n]
        if not ts:
            continue
        phases = [sum(v is not None for v in t["first_success_update"].values()) for t in ts]
        out.append({
            "samples": n,
            "trials": len(ts),
            "mean_phases_successful": round(statistics.fmean(phases), 3),
            "session_success_rate": round(sum(t["success"] for t in ts) / len(ts), 3),
        })  # fmt: skip
    return out


def fig8_summary(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for mode in ("ramp_up", "ramp_down"):
        ts = [t for t in trials if t["mode"] == mode]
        if ts:
            s = summarise(ts)
            out.append({"mode": mode, **s})
    return out


def markdown(report: dict[str, Any]) -> str:
    """Markdown tables of a report: summary, Table II blocks, Fig. 4b, Fig. 8."""
    arms = list(report["summary"])
    lines = ["# Cohort run", ""]
    cfg = report["config"]
    lines.append(f"{len(report['cohort']['patients'])} patients (seed {cfg['seed']}, "
                 f"{len(report['cohort']['rejected'])} draws rejected), initial impedance "
                 f"{cfg['initial_impedance']}, features {cfg['features']}, limit "
                 f"{cfg['max_updates']} updates; {report['wall_s']} s wall, "
                 f"{report['trials_per_min']} trials/min.")  # fmt: skip
    lines += [
        "",
        "## Summary",
        "",
        *SUMMARY_HEAD,
    ]
    lines += [_summary_row(a, report["summary"][a]) for a in arms]
    by = report.get("by_reach")
    if by:
        lines += ["", f"## By reachability (labels {cfg['labels']})", "",
                  *SUMMARY_HEAD]  # fmt: skip
        lines += [_summary_row(f"{a}, {g}", by["summary"][a][g]) for a in arms for g in GROUPS]
        for g in GROUPS:
            lines.append(f"- {g}: {', '.join(by['patients'][g]) or '-'}")
        lines.append(f"- unlabelled (in neither row): {', '.join(by['unlabelled']) or '-'}")
    lines += ["", "## Table II (per block; phases 1-4 = STF, STE, SWF, SWE; * = no success)", ""]
    head = "| block | patient | " + " | ".join(f"{a} phases | {a} updates" for a in arms) + " |"
    lines += [head, "|" + "---|" * (2 + 2 * len(arms))]
    for r in report["table2"]:
        cells = []
        for a in arms:
            ph = ", ".join(map(str, r[f"{a}_phases"])) or "-"
            cells += [ph, f"{r[f'{a}_updates']}{'' if r[f'{a}_success'] else '*'}"]
        lines.append(f"| B{r['block']} | {r['patient']} | " + " | ".join(cells) + " |")
    if report["fig4b"]:
        lines += ["", "## Fig. 4b: offline-only policies", "",
                  "| samples | trials | mean phases successful | session success |",
                  "|---|---|---|---|"]  # fmt: skip
        for r in report["fig4b"]:
            lines.append(f"| {r['samples']} | {r['trials']} | {r['mean_phases_successful']} | "
                         f"{100 * r['session_success_rate']:.0f} % |")  # fmt: skip
    if report["fig8"]:
        lines += ["", "## Fig. 8: level-trained leave-one-out policy on ramps", "",
                  "| mode | n | success | median updates | success w/o policy updates |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for r in report["fig8"]:
            lines.append(
                f"| {r['mode']} | {r['n']} | {100 * r['success_rate']:.1f} % | "
                f"{r['median_updates']:g} | {r['success_without_policy_updates']} |"
            )
    rej = report["cohort"]["rejected"]
    if rej:
        lines += ["", "## Rejected draws", ""] + [f"- {v['name']}: {v['reason']}" for v in rej]
    return "\n".join(lines) + "\n"


SUMMARY_HEAD = (
    "| arm | n | success | median updates | mean updates | phases needing policy "
    "updates | success w/o policy updates | final RMS, deg (median) | final RMS z "
    "(median) | final cycle outside +/- 1 SD (median) |",
    "|---|---|---|---|---|---|---|---|---|---|",
)


def _summary_row(label: str, s: dict[str, Any]) -> str:
    """One row of the summary table (a group without trials shows dashes)."""
    if not s["n"]:
        return f"| {label} | 0 |" + " - |" * 8
    return (f"| {label} | {s['n']} | {100 * s['success_rate']:.1f} % | "
            f"{s['median_updates']:g} | {s['mean_updates']:g} | "
            f"{s['phases_needing_policy_updates']:g} | "
            f"{s['success_without_policy_updates']} | "
            f"{_fmt(s.get('final_rms_deg_median'), '.2f')} | "
            f"{_fmt(s.get('final_rms_z_median'), '.3f')} | "
            f"{_fmt(s.get('final_out_of_band_frac_median'), '.1%')} |")  # fmt: skip


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def plot(report: dict[str, Any], path: Path) -> list[Path]:
    """Success curves per arm (fraction succeeded by update k) and the Fig. 4b curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    limit = report["config"]["max_updates"]
    out = []
    fig, ax = plt.subplots(figsize=(7, 4))
    ks = np.arange(limit + 1)
    for arm in report["summary"]:
        ts = [t for t in report["trials"] if t["arm"] == arm]
        ups = np.array([t["updates"] if t["success"] else np.inf for t in ts])
        ax.step(ks, [(ups <= k).mean() for k in ks], where="post", label=f"{arm} (n={len(ts)})")
    ax.set_xlabel("impedance updates")
    ax.set_ylabel("sessions succeeded")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Cohort: success by impedance update")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    out.append(path)
    if report["fig4b"]:
        p2 = path.with_name(path.stem + "_fig4b.png")
        fig, ax = plt.subplots(figsize=(5, 3.5))
        xs = [r["samples"] for r in report["fig4b"]]
        ax.plot(xs, [r["mean_phases_successful"] for r in report["fig4b"]], "o-")
        ax.set_xlabel("offline training samples")
        ax.set_ylabel("phases successful (mean of 4)")
        ax.set_ylim(0, 4.1)
        ax.grid(alpha=0.3)
        ax.set_title("Offline-only policies (Fig. 4b)")
        fig.tight_layout()
        fig.savefig(p2, dpi=110)
        plt.close(fig)
        out.append(p2)
    return out


def run_cohort(cfg: CohortConfig, json_path: Path | None = None) -> dict[str, Any]:
    """Run, then write FILE (JSON), FILE.md and FILE.png (+ _fig4b.png) when json_path is set."""
    ckpt = None if json_path is None else json_path.with_name(json_path.name + ".partial.jsonl")
    report = CohortRun(cfg, ckpt).run()
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(report, indent=1, default=str))
        json_path.with_suffix(".md").write_text(markdown(report))
        plot(report, json_path.with_suffix(".png"))
    return report


# ------------------------------------------------------------------------------ CLI
def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register `cohort` on an argparse subparsers object."""
    p = sub.add_parser("cohort", help="PICE protocols over a virtual cohort, in parallel")
    p.add_argument("--patients", type=int, default=48, help="cohort size (validated draws)")
    p.add_argument("--seed", type=int, default=0, help="population and session seed")
    p.add_argument("--arms", default="random,loo", help="random plus any of loo, pooled, twin")
    p.add_argument(
        "--initial-impedance",
        choices=("start", "random"),
        default="random",
        help="start: the sim's start set; random: one random feasible set per block (default)",
    )
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--json", type=Path, default=None, help="report file (.md/.png beside it)")
    p.add_argument("--ray", default=None, help="Ray address, or 'local' (needs extra 'ray')")
    p.add_argument(
        "--features",
        choices=tuple(STATE_KINDS),
        default="time",
        help="state: time (peak errors) or harmonic (Fourier coefficients) (default time)",
    )
    p.add_argument(
        "--max-updates", type=int, default=135, help="updates per trial before it fails (135)"
    )
    p.add_argument("--fig4b", type=int, default=0, help="patients for the Fig. 4b protocol")
    p.add_argument("--fig8", type=int, default=0, help="patients for the Fig. 8 protocol")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--labels",
        type=Path,
        default=None,
        help="reachability labels (python -m benchmarks.reach_labels): report reachable and "
        "unreachable patients apart",
    )
    p.add_argument(
        "--spec",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra session spec field for every trial (e.g. session_model_every=0)",
    )
    p.add_argument(
        "--variant",
        default="product",
        help="named tuning variant of every trial (benchmarks.research.variants: product, "
        "paper_scaling, whole_cycle, paper, reset_all, timing_weighted, lspi, random_policy)",
    )
    p.set_defaults(func=main)


add_command = add_parser  # the server.cli command convention


def config_from_args(args: argparse.Namespace) -> CohortConfig:
    return CohortConfig(
        patients=args.patients,
        seed=args.seed,
        arms=tuple(a.strip() for a in args.arms.split(",") if a.strip()),
        initial_impedance=args.initial_impedance,
        workers=args.workers,
        ray=args.ray,
        features=args.features,
        max_updates=args.max_updates,
        fig4b=args.fig4b,
        fig8=args.fig8,
        progress=not args.quiet,
        labels=None if args.labels is None else str(args.labels),
        spec_options={k: _spec_value(v) for k, v in (kv.split("=", 1) for kv in args.spec)},
        variant=args.variant,
    )


def _spec_value(text: str) -> Any:
    """A --spec value: JSON when it parses (numbers, true, null), else the plain string."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def main(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
    except ValueError as e:
        print(f"cohort: {e}")
        return 2
    if cfg.ray:
        os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    report = run_cohort(cfg, args.json)
    for arm, s in report["summary"].items():
        print(f"{arm:>7}: success {100 * s['success_rate']:.1f} % of {s['n']}, median "
              f"{s['median_updates']:g}, mean {s['mean_updates']:g} updates; final profile "
              f"RMS {_fmt(s.get('final_rms_deg_median'), '.2f')} deg, RMS z "
              f"{_fmt(s.get('final_rms_z_median'), '.3f')}, outside the band "
              f"{_fmt(s.get('final_out_of_band_frac_median'), '.1%')} (medians)")  # fmt: skip
    by = report.get("by_reach", {}).get("summary", {})
    for arm, groups in by.items():
        for g, s in groups.items():
            if s["n"]:
                print(f"{arm:>7}, {g}: success {100 * s['success_rate']:.1f} % of {s['n']}, "
                      f"median {s['median_updates']:g} updates")  # fmt: skip
    if args.json:
        print(f"wrote {args.json} (+ .md, .png)")
    return 0


__all__ = ["ARMS", "CohortConfig", "CohortRun", "Executor", "Trial", "run_cohort", "run_trial"]
