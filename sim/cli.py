"""`python -m sim`: walk a preset and print per-phase features; sensitivity table.

python -m sim walk --preset default --cycles 20 [--params start|near] [--mode level]
                   [--seed 0] [--png out.png]
python -m sim sensitivity [--preset default] [--params near] [--cycles 12]
python -m sim record --out gait.csv [--preset default] [--params start] [--cycles 6]
                     [--mode level] [--seed 0]
python -m sim presets
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from plant.types import PHASES, SAMPLE_RATE_HZ, GaitCycle, ImpedanceParams
from sim.normative import MEAN_DEG, PCT, SD_DEG, TARGET_PEAK_DEG, TARGET_PEAK_FRAC
from sim.params import NEAR_TARGET_PARAMS, START_PARAMS
from sim.patients import PRESETS, get_patient
from sim.peaks import cycle_peaks
from sim.plant import MODES, SimPlant

PARAM_SETS: dict[str, ImpedanceParams] = {"start": START_PARAMS, "near": NEAR_TARGET_PARAMS}


def _resample(c: GaitCycle, n: int = 101) -> NDArray[np.float64]:
    z = (c.t_s - c.t_s[0]) / c.duration_s
    return np.interp(np.linspace(0.0, 1.0, n), z, c.knee_angle_deg)


def _walk(args: argparse.Namespace) -> int:
    plant = SimPlant(get_patient(args.preset), mode=args.mode, seed=args.seed)
    plant.apply(PARAM_SETS[args.params])
    t0 = time.perf_counter()
    cycles = plant.walk(args.cycles)
    wall = time.perf_counter() - t0
    ok = [c for c in cycles if c.ok]
    flagged = len(cycles) - len(ok)
    print(f"{args.preset} ({args.mode}, seed {args.seed}, params {args.params}): "
          f"{len(cycles)} cycles, {flagged} flagged, falls {plant.falls}, "
          f"mean duration {np.mean([c.duration_s for c in cycles]):.3f} s, "
          f"{len(cycles) / wall:.0f} cycles/s")  # fmt: skip
    if not ok:
        print("no unflagged cycle: nothing to report")
        return 1
    pk = np.array([cycle_peaks(c)[0] for c in ok])
    tm = np.array([cycle_peaks(c)[1] for c in ok])
    print(f"{'phase':6} {'peak deg':>9} {'sd':>5} {'target':>7} {'error':>6} "
          f"{'time %':>7} {'target':>7} {'error':>6}")  # fmt: skip
    for i, name in enumerate(PHASES):
        a, t = pk[:, i].mean(), tm[:, i].mean() * 100
        print(f"{name:6} {a:9.2f} {pk[:, i].std():5.2f} {TARGET_PEAK_DEG[i]:7.2f} "
              f"{a - TARGET_PEAK_DEG[i]:+6.2f} {t:7.1f} {TARGET_PEAK_FRAC[i] * 100:7.1f} "
              f"{t - TARGET_PEAK_FRAC[i] * 100:+6.1f}")  # fmt: skip
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4.5))
        ax.fill_between(PCT, MEAN_DEG - SD_DEG, MEAN_DEG + SD_DEG, color="0.85",
                        label="Bovi 2011 adult natural, mean +/- SD")  # fmt: skip
        ax.plot(PCT, MEAN_DEG, color="0.4", lw=1.5)
        for c in ok:
            ax.plot(PCT, _resample(c), color="tab:blue", lw=0.6, alpha=0.4)
        ax.plot(PCT, np.mean([_resample(c) for c in ok], axis=0), color="tab:blue", lw=2,
                label=f"sim {args.preset}, {args.params} set (mean of {len(ok)})")  # fmt: skip
        ax.scatter(TARGET_PEAK_FRAC * 100, TARGET_PEAK_DEG, color="k", zorder=3, s=15,
                   label="targets")  # fmt: skip
        ax.scatter(tm.mean(0) * 100, pk.mean(0), color="tab:red", zorder=3, s=15,
                   label="sim peaks")  # fmt: skip
        ax.set(xlabel="gait cycle (%)", ylabel="knee flexion (deg)", xlim=(0, 100))
        ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)
        print(f"wrote {args.png}")
    return 0


def _sensitivity(args: argparse.Namespace) -> int:
    from sim.sensitivity import sensitivity

    s = sensitivity(get_patient(args.preset), PARAM_SETS[args.params], n_cycles=args.cycles,
                    mode=args.mode)  # fmt: skip
    print("base peaks (deg):", np.round(s.base_angle_deg, 2),
          "times (%):", np.round(s.base_time_frac * 100, 1))  # fmt: skip
    print(s.table_markdown())
    print("authority per phase (deg):", np.round(s.authority_deg(), 2))
    return 0


RECORD_COLUMNS = ("t_s", "knee_angle_deg", "knee_velocity_deg_s", "load_n", "phase")


def _record(args: argparse.Namespace) -> int:
    """Walk consecutive cycles and write them as a gait recording (CSV with a # header).

    The file is what a device without a patient replays (agents/osl --offline): one row per
    sample at the plant's sample rate, contiguous in time, phase labels 0..3 (STF..SWE).
    """
    plant = SimPlant(get_patient(args.preset), mode=args.mode, seed=args.seed)
    plant.apply(PARAM_SETS[args.params])
    cycles = plant.walk(args.cycles)
    cmd = (f"python -m sim record --preset {args.preset} --params {args.params} "
           f"--cycles {args.cycles} --mode {args.mode} --seed {args.seed}")  # fmt: skip
    header = [
        "kneetune gait recording v1 (MuJoCo walker, sim/)",
        f"made by: {cmd}",
        f"sample_rate_hz: {SAMPLE_RATE_HZ:g}",
        f"body_weight_n: {cycles[0].body_weight_n:.4f}",
        f"cycles: {len(cycles)} (flagged: {sum(1 for c in cycles if c.flags)})",
        "units: t_s s since the walker started, knee_angle_deg deg (flexion +), "
        "knee_velocity_deg_s deg/s, load_n N (axial, compression +), phase 0..3 = "
        + ", ".join(PHASES),
    ]
    with open(args.out, "w", encoding="utf-8") as f:
        f.writelines(f"# {line}\n" for line in header)
        f.write(",".join(RECORD_COLUMNS) + "\n")
        for c in cycles:
            for t, a, v, ld, ph in zip(c.t_s, c.knee_angle_deg, c.knee_velocity_deg_s, c.load_n,
                                       c.phase, strict=True):  # fmt: skip
                f.write(f"{t:.3f},{a:.4f},{v:.3f},{ld:.2f},{int(ph)}\n")
    n = sum(c.n_samples for c in cycles)
    print(f"wrote {args.out}: {len(cycles)} cycles, {n} samples")
    return 0


def _presets(_: argparse.Namespace) -> int:
    for p in PRESETS.values():
        print(
            f"{p.name:12} {p.body_mass_kg:6.1f} kg {p.height_m:5.2f} m "
            f"{p.cadence_steps_per_min:5.1f} steps/min {p.side:5} variability {p.variability}"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, func in (("walk", _walk), ("sensitivity", _sensitivity)):
        s = sub.add_parser(name)
        s.add_argument("--preset", default="default", choices=sorted(PRESETS))
        s.add_argument("--params", default="start" if name == "walk" else "near",
                       choices=sorted(PARAM_SETS))  # fmt: skip
        s.add_argument("--mode", default="level", choices=sorted(MODES))
        s.add_argument("--cycles", type=int, default=20 if name == "walk" else 12)
        s.add_argument("--seed", type=int, default=0)
        if name == "walk":
            s.add_argument("--png", default=None, help="save a plot against the normative band")
        s.set_defaults(func=func)
    r = sub.add_parser("record", help="write consecutive cycles as a gait recording (CSV)")
    r.add_argument("--out", required=True, help="CSV file to write")
    r.add_argument("--preset", default="default", choices=sorted(PRESETS))
    r.add_argument("--params", default="start", choices=sorted(PARAM_SETS))
    r.add_argument("--mode", default="level", choices=sorted(MODES))
    r.add_argument("--cycles", type=int, default=6)
    r.add_argument("--seed", type=int, default=0)
    r.set_defaults(func=_record)
    sub.add_parser("presets").set_defaults(func=_presets)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    return int(args.func(args))
