"""Harmonic against time-domain state in full online sessions on the sim presets.

Protocol (the same as app.demo.run_trial, with the state kind as the one difference):
zero initial policy, start set sim.params.START_PARAMS, 135 updates at most, 4 cycles per
update, every phase tuned, seeds SEEDS, on the default patient and every preset of
sim.patients.PRESETS. Per session: success, updates, and the normative-band error of the
final knee profile (the cycles of the last update): the RMS z-score (knee - mean) / SD over
the whole cycle and over each FSM phase window (research.whole_cycle.band_rms; 1 = the edge of the
+/- 1 SD band), and the RMS error in deg against the normative mean.

Run alone: `python -m benchmarks.harmonic_sessions` (prints JSON), or as part of
`python -m benchmarks bench_harmonic`.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

SEEDS = (0, 1, 2)
MAX_UPDATES = 135


def final_profile_error(
    store: Any, sid: str, curve_name: str, update: int | None = None
) -> dict[str, Any]:
    """Band errors of one update's usable cycles (means over them); the last by default."""
    from benchmarks.research.whole_cycle import band_rms
    from tuner.normative import load_curve

    curve = load_curve(curve_name)
    rows = store.list_cycles(sid)
    last = max(r["update_index"] for r in rows) if update is None else update
    whole, windows, deg = [], [], []
    for r in rows:
        if r["update_index"] != last or r["flags"]:
            continue
        y, t = np.asarray(r["knee_angle_deg"]), np.asarray(r["t_s"])
        ph, dur = np.asarray(r["phase"]), float(r["duration_s"])
        whole.append(band_rms(y, curve, t, dur)[0])
        windows.append(band_rms(y, curve, t, dur, ph))
        z = (t - t[0]) / dur
        deg.append(
            float(np.sqrt(np.mean((y - np.interp(z, curve.pct / 100, curve.mean_deg)) ** 2)))
        )
    return {
        "rms_z": round(float(np.mean(whole)), 3),
        "rms_z_windows": [round(float(v), 3) for v in np.mean(windows, axis=0)],
        "rms_deg": round(float(np.mean(deg)), 2),
    }


def session(
    manager: Any,
    preset: str,
    seed: int,
    features: str,
    start: str = "zero",
    policy_id: str | None = None,
    pretrained_phases: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """One session of `features` on `preset` from the `start` policy (zero, random or
    pretrained with policy_id); its outcome and final profile. With start "pretrained",
    the phases not in pretrained_phases (those the pre-training refused) start random, as
    in the cohort runner."""
    from benchmarks.research.variants import VARIANTS
    from plant.types import PHASES
    from sim.params import START_PARAMS

    given = PHASES if pretrained_phases is None else pretrained_phases
    pretrained = given if start == "pretrained" else ()  # the others start random
    random = tuple(p for p in PHASES if start != "zero" and p not in pretrained)
    store = manager.store
    patient = store.create_patient({"name": f"Virtual patient ({preset})", "preset": preset})
    s = manager.create(
        {
            "patient_id": patient["id"],
            "plant": {"kind": "sim", "preset": preset, "pace": None},
            "initial_params": START_PARAMS.to_mapping(),
            "phases": {
                p: {"features": features, "initial_policy": "pretrained", "policy_id": policy_id}
                if p in pretrained
                else {"features": features}
                for p in PHASES
            },
            "max_updates": MAX_UPDATES,
            "seed": seed,
        },
        "bench",
        replace(VARIANTS["product"], random_policy=random),
    )
    manager.start(s["id"], "bench")
    end = manager.wait(s["id"], 900)
    return {
        "session_id": s["id"],
        "preset": preset,
        "seed": seed,
        "features": features,
        "start": start,
        "success": end["state"] == "succeeded",
        "updates": int(end["update_index"]),
        **final_profile_error(store, s["id"], "adult_natural"),
    }


def summarise(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, censored mean updates and final band errors of a set of sessions."""
    default = [r for r in rs if r["preset"] == "default"] or rs
    return {
        "success_rate": round(sum(r["success"] for r in rs) / len(rs), 3),
        "default_success_rate": round(sum(r["success"] for r in default) / len(default), 3),
        "mean_updates_censored": round(statistics.fmean(r["updates"] for r in rs), 1),
        "final_rms_z_mean": round(statistics.fmean(r["rms_z"] for r in rs), 3),
        "final_rms_z_default": round(statistics.fmean(r["rms_z"] for r in default), 3),
        "final_rms_deg_mean": round(statistics.fmean(r["rms_deg"] for r in rs), 2),
        "final_rms_z_windows_mean": [
            round(float(v), 3) for v in np.mean([r["rms_z_windows"] for r in rs], axis=0)
        ],
    }


def compare_pretrained(
    tmp: Path, seeds: tuple[int, ...] = (0, 1, 2, 3), collections: tuple[int, ...] = (100, 200)
) -> dict[str, Any]:
    """Offline pre-training from stored sessions, per state kind and data collection: one
    random-start session on each preset but the default patient (the stored data; session
    seeds collection + i), app.pretrain on their pooled samples, then sessions on the
    default patient from the pre-trained policy (seeds `seeds`)."""
    from app.bus import Bus
    from app.pretrain import pretrain
    from app.session.manager import SessionManager
    from app.storage.store import Store
    from plant.types import PHASES
    from sim.patients import PRESETS

    others = [p for p in PRESETS if p != "default"]
    store = Store(tmp / "harmonic_pretrained.db")
    manager = SessionManager(store, Bus())
    out: dict[str, Any] = {"collection_presets": others, "seeds": list(seeds)}
    try:
        for features in ("time", "harmonic"):
            for c in collections:
                coll = [
                    session(manager, p, c + i, features, "random") for i, p in enumerate(others)
                ]
                pid = pretrain(
                    store,
                    {"session_ids": [r["session_id"] for r in coll], "features": features},
                )
                trained = tuple(store.get_policy(pid)["data"]["phases"])
                pre = [
                    session(manager, "default", s, features, "pretrained", pid, trained)
                    for s in seeds
                ]
                out[f"{features}_collection_{c}"] = {
                    "collection_success_rate": round(
                        sum(r["success"] for r in coll) / len(coll), 3
                    ),
                    "pretrained": summarise(pre),
                    "refused_phases": [p for p in PHASES if p not in trained],
                    "pretrained_updates": [r["updates"] for r in pre],
                }
    finally:
        manager.shutdown()
        store.close()
    return out


def compare(tmp: Path, presets: list[str] | None = None) -> dict[str, Any]:
    """Both state kinds on every preset and seed; per-kind summaries and every session."""
    from app.bus import Bus
    from app.session.manager import SessionManager
    from app.storage.store import Store
    from sim.patients import PRESETS

    names = presets or list(PRESETS)
    store = Store(tmp / "harmonic_sessions.db")
    manager = SessionManager(store, Bus())
    runs: list[dict[str, Any]] = []
    try:
        for features in ("time", "harmonic"):
            for preset in names:
                for seed in SEEDS:
                    runs.append(session(manager, preset, seed, features))
    finally:
        manager.shutdown()
        store.close()
    out: dict[str, Any] = {"presets": names, "seeds": list(SEEDS)}
    for features in ("time", "harmonic"):
        out[features] = summarise([r for r in runs if r["features"] == features])
    out["runs"] = [{k: v for k, v in r.items() if k != "session_id"} for r in runs]
    return out


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        if sys.argv[1:] == ["pretrained"]:
            print(json.dumps(compare_pretrained(Path(d)), indent=1))
        else:
            print(json.dumps(compare(Path(d), sys.argv[1:] or None), indent=1))
