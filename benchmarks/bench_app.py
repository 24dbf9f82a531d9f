"""App benchmarks: demo wall time, storage write latency per update, pre-trained vs random.

- demo_wall_s: the headless demo (`python -m app demo`, zero initial policy, default patient)
  end to end, including exports and the .rrd.
- commit_p50_ms / commit_p99_ms: wall time of the one transaction that stores an impedance
  update (update row, samples, 4 gait cycles, events, engine snapshot), measured on every
  update of the demo session (SQLite WAL, synchronous=FULL, file in a temporary directory).
- cohort_*: updates to success over the 6 sim presets, random vs pre-trained start
  (research.cohort protocol), for two data collections (seeds 0 and 1); failed sessions count as
  the 135-update limit. Plot:
  benchmarks/results/app_cohort.png.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).parent / "results"
SEEDS = (0, 1)
"""Data collections over the cohort; the pre-training data (and so the result) vary a lot."""


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def _demo(tmp: Path) -> dict[str, Any]:
    from app import demo
    from app.session import records

    times: list[float] = []
    original = records.commit_update

    def timed(*a: Any, **k: Any) -> None:
        t0 = time.perf_counter()
        original(*a, **k)
        times.append(time.perf_counter() - t0)

    records.commit_update = timed
    try:
        parser = argparse.ArgumentParser()
        demo.add_command(parser.add_subparsers())
        args = parser.parse_args(["demo", "--quiet", "--data-dir", str(tmp / "demo")])
        t0 = time.perf_counter()
        code = demo.run(args)
        wall = time.perf_counter() - t0
    finally:
        records.commit_update = original
    return {
        "demo_wall_s": round(wall, 2),
        "demo_exit_code": code,
        "demo_updates": len(times),
        "commit_p50_ms": round(1000 * _percentile(times, 0.5), 2),
        "commit_p99_ms": round(1000 * _percentile(times, 0.99), 2),
        "commit_mean_ms": round(1000 * statistics.fmean(times), 2),
    }


def _plot(out: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = out["presets"]
    x = range(len(presets))
    fig, ax = plt.subplots(figsize=(10, 4.5))
    w = 0.38
    for off, key, label in (
        (-w / 2, "random", "random start"),
        (w / 2, "pretrained", "pre-trained start"),
    ):
        bars = ax.bar([i + off for i in x], out[key]["updates"], w, label=label)
        for bar, ok in zip(bars, out[key]["success"], strict=True):
            if not ok:  # censored at the limit: no success
                bar.set_hatch("//")
                bar.set_alpha(0.5)
    ax.axhline(135, color="grey", ls="--", lw=1, label="limit (135)")
    ax.set_xticks(list(x), presets, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("impedance updates to success")
    ax.set_title("PICE on the sim: pre-trained vs random initial policy (hatched: no success)")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pool(outs: list[dict[str, Any]]) -> dict[str, Any]:
    """One comparison over several data collections: lists concatenated in seed order."""
    pooled: dict[str, Any] = {
        "presets": [f"{p}/s{i}" for i, o in enumerate(outs) for p in o["presets"]]
    }
    for key in ("random", "pretrained"):
        m = {
            k: [v for o in outs for v in o[key][k]]
            for k in ("updates", "success", "policy_updates")
        }
        m["mean_updates"] = sum(m["updates"]) / len(m["updates"])
        m["success_rate"] = sum(m["success"]) / len(m["success"])
        pooled[key] = m
    return pooled


def _cohort(tmp: Path) -> dict[str, Any]:
    from app.bus import Bus
    from app.session.manager import SessionManager
    from app.storage.store import Store
    from benchmarks.research.cohort import compare_starts
    from sim.patients import PRESETS

    store = Store(tmp / "cohort.db")
    manager = SessionManager(store, Bus())
    t0 = time.perf_counter()
    outs = [compare_starts(manager, list(PRESETS), seed=s) for s in SEEDS]
    wall = time.perf_counter() - t0
    manager.shutdown()
    store.close()
    out = _pool(outs)
    png = RESULTS / "app_cohort.png"
    _plot(out, png)
    r, p = out["random"], out["pretrained"]
    figures: dict[str, Any] = {
        "cohort_patients": len(PRESETS),
        "cohort_presets": list(PRESETS),
        "cohort_collections_seeds": list(SEEDS),
    }
    for s, o in zip(SEEDS, outs, strict=True):
        figures[f"cohort_s{s}_random_updates"] = o["random"]["updates"]
        figures[f"cohort_s{s}_pretrained_updates"] = o["pretrained"]["updates"]
    figures |= {
        "cohort_random_mean_updates": round(r["mean_updates"], 1),
        "cohort_pretrained_mean_updates": round(p["mean_updates"], 1),
        "cohort_random_success_rate": round(r["success_rate"], 3),
        "cohort_pretrained_success_rate": round(p["success_rate"], 3),
        "cohort_random_policy_updates": r["policy_updates"],
        "cohort_pretrained_policy_updates": p["policy_updates"],
        "cohort_wall_s": round(wall, 1),
        "cohort_plot": str(png),
    }
    return figures


def run() -> dict[str, object]:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        return {**_demo(tmp), **_cohort(tmp)}


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v}")
