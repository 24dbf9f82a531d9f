"""`kneetune demo` (also `make demo`): a full headless tuning session against the sim.

Creates a virtual patient from a sim preset, runs one session with a tqdm progress bar (one
tick per impedance update), then prints per phase the impedance updates, policy updates,
final errors, final parameters and success, and where the database, the exports and the
.rrd recording were written. Exit code 0 when the session succeeded.
"""

from __future__ import annotations

import argparse
import sys
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import orjson
from tqdm import tqdm

from app.bus import Bus
from app.session.manager import SessionManager
from app.session.variant import PRODUCT, TuningVariant
from app.settings import Settings, get_settings
from app.storage.export import export_json, export_zip
from app.storage.recording import write_rrd
from app.storage.store import Store
from plant.types import PARAM_UNITS, PHASES


def add_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("demo", help="headless tuning session against the simulated patient")
    p.add_argument("--patient", default="default", help="sim patient preset (default: default)")
    p.add_argument(
        "--mode",
        default="level",
        choices=("level", "ramp_up", "ramp_down"),
        help="walking mode (default level)",
    )
    p.add_argument("--seed", type=int, default=0, help="session seed (bit-for-bit repeatable)")
    p.add_argument("--max-updates", type=int, default=None, help="limit (default: settings)")
    p.add_argument(
        "--initial-policy",
        default="zero",
        choices=("zero", "random", "pretrained"),
        help="zero: no adjustment until learnt; random: random PSD Q; pretrained: --policy-id",
    )
    p.add_argument("--policy-id", default=None, help="stored offline policy (pretrained start)")
    p.add_argument("--data-dir", type=Path, default=None, help="override KNEETUNE_DATA_DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


@dataclass(frozen=True)
class Trial:
    """Outcome of one full sim session (run_trial; the demo's warm-up and the research cohort
    runner, benchmarks/research/cohort.py, run them)."""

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
    initial_params: dict[str, dict[str, float]] | None = None,
    features: str = "time",
    online: bool = True,
    phase_starts: dict[str, str] | None = None,
    spec_options: dict[str, Any] | None = None,
    record: dict[str, Any] | None = None,
    variant: TuningVariant = PRODUCT,
) -> Trial:
    """Run one full sim session on a fresh virtual patient `preset` (any get_patient name).

    start is the initial policy of every phase ("zero", "random", "pretrained"), unless
    phase_starts names it per phase; online False deploys the initial policy only. record
    adds fields to the patient record (body_mass_kg, ...); a spec with `twin` starts once
    its twin search ended. variant is the tuning variant (a preset of
    benchmarks.research.variants); a "random" start is its random initial Q, and the trial
    may walk a generated cohort patient.
    """
    from sim.params import START_PARAMS

    store = manager.store
    patient = store.create_patient(
        {"name": f"Virtual patient ({preset})", "preset": preset, **(record or {})}
    )
    starts = phase_starts or dict.fromkeys(PHASES, start)
    phases = {
        p: {
            "initial_policy": "pretrained" if starts[p] == "pretrained" else "zero",
            "policy_id": policy_id if starts[p] == "pretrained" else None,
            "features": features,
            "online": online,
        }
        for p in PHASES
    }
    s = manager.create(
        {
            "patient_id": patient["id"],
            "plant": {"kind": "sim", "preset": preset, "pace": None},
            "mode": mode,
            "initial_params": initial_params or START_PARAMS.to_mapping(),
            "phases": phases,
            "max_updates": max_updates,
            "seed": seed,
            **(spec_options or {}),
        },
        "cohort",
        replace(
            variant,
            random_policy=tuple(
                p for p in PHASES if starts[p] == "random" or p in variant.random_policy
            ),
            generated_patients=True,
        ),
    )
    manager.wait_twin(s["id"])
    manager.start(s["id"], "cohort")
    end = manager.wait(s["id"])
    ups = store.list_updates(s["id"])
    pol = sum(v["policy_updates"] for v in ups[-1]["phases"].values()) if ups else 0
    return Trial(s["id"], preset, start, seed, end["state"], int(end["update_index"]), pol)


def create_virtual_patient(store: Store, preset: str) -> dict[str, Any]:
    from sim.patients import get_patient

    person = get_patient(preset)
    return store.create_patient(
        {
            "name": f"Virtual patient ({preset})",
            "preset": preset,
            "body_mass_kg": person.body_mass_kg,
            "height_m": person.height_m,
            "side": person.side,
            "cadence_steps_per_min": person.cadence_steps_per_min,
        }
    )


def demo_spec(patient_id: str, args: argparse.Namespace, max_updates: int) -> dict[str, Any]:
    from sim.params import START_PARAMS

    start = "pretrained" if args.initial_policy == "pretrained" else "zero"  # random: demo_variant
    phase = {"initial_policy": start, "policy_id": args.policy_id}
    return {
        "patient_id": patient_id,
        "plant": {"kind": "sim", "preset": args.patient, "pace": None},
        "mode": args.mode,
        "initial_params": START_PARAMS.to_mapping(),
        "phases": {p: dict(phase) for p in PHASES},
        "max_updates": max_updates,
        "seed": args.seed,
    }


def demo_variant(args: argparse.Namespace) -> TuningVariant:
    """The product's tuning; with --initial-policy random every phase starts from a random Q
    (a research start, app.session.variant)."""
    if args.initial_policy != "random":
        return PRODUCT
    return replace(PRODUCT, name="random_policy", random_policy=PHASES)


def summary(store: Store, sid: str) -> list[str]:
    """Per-phase lines: updates to success, policy updates, final errors and parameters."""
    ups = store.list_updates(sid)
    session = store.get_session(sid)
    events = store.list_events(sid)
    success_at: dict[str, int] = {}
    for e in events:
        if e["kind"] == "phase_success" and e["phase"] is not None:
            success_at.setdefault(e["phase"], e["update_index"])
    lines = [
        f"session {sid}: {session['state']} ({session['reason']}) after "
        f"{session['update_index']} impedance updates"
    ]
    if not ups:
        return lines
    last = ups[-1]
    initial = session["spec"]["initial_params"]
    for p in PHASES:
        changed, prev = 0, initial[p] if initial else None
        for u in ups:
            changed += u["params"][p] != prev
            prev = u["params"][p]
        ph = last["phases"][p]
        prm = last["params"][p]
        params = ", ".join(
            f"{k.split('_')[0]}={prm[k]:.4g} {unit}" for k, unit in PARAM_UNITS.items()
        )
        done = "success" if ph["status"] == "success" else "no success"
        if p in success_at:
            done += f" (first at update {success_at[p]})"
        lines.append(
            f"  {p}: {done}; impedance updates {changed} of {len(ups)}; policy updates "
            f"{ph['policy_updates']}; final peak error {ph['peak_error_deg']:+.2f} deg, "
            f"timing error {ph['time_error_pct']:+.2f} %; params {params}"
        )
    return lines


def warm_up(manager: SessionManager, patient: str, seed: int, max_updates: int) -> str:
    """Pre-train from "previous sessions": random-start sessions on the other presets."""
    from app.pretrain import pretrain
    from sim.patients import PRESETS

    others = [p for p in PRESETS if p != patient]
    print(f"pre-training: {len(others)} random-start sessions on {', '.join(others)}")
    trials = [
        run_trial(manager, p, seed + 1000 + i, "random", max_updates=max_updates)
        for i, p in enumerate(others)
    ]
    pid = pretrain(
        manager.store, {"session_ids": [t.session_id for t in trials], "name": "demo warm-up"}
    )
    n = {p: v["n_samples"] for p, v in manager.store.get_policy(pid)["data"]["phases"].items()}
    print(f"pre-trained policy {pid} (offline PICE, samples per phase {n})")
    return pid


def run(args: argparse.Namespace) -> int:
    base = get_settings()
    settings = (
        base
        if args.data_dir is None
        else Settings(
            **{**base.model_dump(), "data_dir": args.data_dir, "db_path": None, "exports_dir": None}
        )
    )
    from app.storage.lock import DatabaseLockedError

    try:
        store = Store(settings.database, writer=True)
    except DatabaseLockedError as e:  # a second writer on this database: refuse to start
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 2
    bus = Bus()
    manager = SessionManager(store, bus, settings)
    max_updates = args.max_updates or settings.max_updates
    if args.initial_policy == "pretrained" and not args.policy_id:
        args.policy_id = warm_up(manager, args.patient, args.seed, max_updates)
    patient = create_virtual_patient(store, args.patient)
    s = manager.create(demo_spec(patient["id"], args, max_updates), "demo", demo_variant(args))
    sid = s["id"]
    bar = tqdm(
        total=max_updates,
        unit="update",
        desc="tuning",
        disable=args.quiet,
        file=sys.stdout,
        dynamic_ncols=True,
    )
    lock = threading.Lock()

    def on_message(data: bytes) -> None:
        msg = orjson.loads(data)
        if msg["type"] != "update":
            return
        errs = " ".join(
            f"{p}{v['peak_error_deg']:+.1f}" + ("*" if v["status"] == "success" else "")
            for p, v in msg["phases"].items()
        )
        with lock:
            bar.update(1)
            bar.set_postfix_str(errs)

    sub = bus.subscribe(sid, on_message, replay=False)
    manager.start(sid, "demo")
    end = manager.wait(sid)
    sub.close()
    bar.close()
    out = settings.exports
    out.mkdir(parents=True, exist_ok=True)
    (out / f"session-{sid}.json").write_bytes(export_json(store, sid))
    (out / f"session-{sid}.zip").write_bytes(export_zip(store, sid))
    rrd = write_rrd(store, sid, out / f"session-{sid}.rrd")
    for line in summary(store, sid):
        print(line)
    print(f"database:  {settings.database.resolve()}")
    print(f"export:    {(out / f'session-{sid}.json').resolve()} (+ .zip with CSV tables)")
    print(f"recording: {rrd.resolve()} (open with: rerun {rrd})")
    manager.shutdown()
    store.close()
    return 0 if end["state"] == "succeeded" else 1
