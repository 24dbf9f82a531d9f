"""The sound side measured (docs/research/tuning.md "The sound side").

`python -m benchmarks.sound_side [--cycles N] [--params start|near] [NAME ...]` walks each
patient (any sim.patients.get_patient name; default: the six presets and gen0_0..gen0_3) at
the start set (or the near-target set) in both sound-side modes, "reference" and
"transfemoral", and prints per walk: the sound and prosthetic stance (heel strike to toe-off
by each foot's load, tuner.symmetry thresholds) as fractions of their cycles, the walked
cycle over the nominal period, and the sound knee's per-phase timing error against its own
(warped) reference table, in % of the walked sound cycle (median over the sound cycles).
The reference walker is measured with Walker(record_sound=True), which only reads its sound
knee and foot.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from plant.types import ImpedanceParams
from sim.params import NEAR_TARGET_PARAMS, START_PARAMS
from sim.patients import PRESETS, Patient, get_patient, with_changes
from sim.reference import TABLE_SIZE, build_reference, warp_reference
from sim.walker import Walker, WalkerConfig
from tuner.normative import window_features
from tuner.symmetry import sound_cycles, stance_fractions

PARAMS: dict[str, ImpedanceParams] = {"start": START_PARAMS, "near": NEAR_TARGET_PARAMS}
DEFAULT_PATIENTS: tuple[str, ...] = (*PRESETS, "gen0_0", "gen0_1", "gen0_2", "gen0_3")
WARMUP_CYCLES = 6
SEED = 0


def reference_knee_times_frac(patient: Patient, config: WalkerConfig) -> NDArray[np.float64]:
    """Per-phase extremum times (cycle fraction) of the sound knee's reference table, as the
    walker builds it for this patient's sound side (warped for "transfemoral"); the times do
    not depend on the knee's amplitude scale."""
    knee = build_reference(knee_scale=patient.knee_scale)
    if patient.sound_side == "transfemoral":
        knee = warp_reference(knee, config.sound_stance_frac)
    z = np.arange(TABLE_SIZE, dtype=np.float64) / TABLE_SIZE
    return window_features(np.rad2deg(knee.knee), z).peak_time_frac


@dataclass(frozen=True)
class SoundWalk:
    """What one walk measured (fractions of the cycle; timing errors sound - reference)."""

    patient: str
    mode: str
    ok_cycles: int
    sound_stance_frac: float
    prosthetic_stance_frac: float
    cycle_over_period: float
    timing_error_frac: NDArray[np.float64]


def measure(
    name: str, mode: str, n_cycles: int, params: ImpedanceParams = START_PARAMS
) -> SoundWalk:
    """Walk `name` with sound_side `mode` at `params` for n_cycles after the warm-up."""
    p = with_changes(get_patient(name), sound_side=mode)
    w = Walker(p, seed=SEED, record_sound=True)
    w.set_impedance(params.to_array())
    ok = [c for c in w.run(n_cycles, discard=WARMUP_CYCLES) if c.ok]
    t = [c.t_s for c in ok]
    sound = sound_cycles(
        t,
        [c.sound_knee_angle_deg for c in ok],  # type: ignore[misc]
        [c.sound_load_n for c in ok],  # type: ignore[misc]
        w.bw_n,
    )
    expected = reference_knee_times_frac(p, w.cfg)
    nan4 = np.full(4, np.nan)
    err = np.median([c.features().peak_time_frac - expected for c in sound], axis=0)
    prosthetic = stance_fractions(t, [c.load_n for c in ok], w.bw_n)
    return SoundWalk(
        patient=name,
        mode=mode,
        ok_cycles=len(ok),
        sound_stance_frac=float(np.median([c.stance_frac for c in sound])) if sound else np.nan,
        prosthetic_stance_frac=float(np.median(prosthetic)) if prosthetic else np.nan,
        cycle_over_period=float(np.median([c.duration_s for c in ok])) / p.period_s,
        timing_error_frac=err if sound else nan4,
    )


def table(walks: Sequence[SoundWalk]) -> str:
    """The walks as a Markdown table (stances and timing errors in % of the cycle)."""
    head = (
        "| patient | sound side | ok cycles | sound stance % | prosthetic stance % | "
        "cycle / period | sound knee timing error STF, STE, SWF, SWE (% of cycle) |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    rows = [
        f"| {w.patient} | {w.mode} | {w.ok_cycles} | {100 * w.sound_stance_frac:.1f} | "
        f"{100 * w.prosthetic_stance_frac:.1f} | {w.cycle_over_period:.3f} | "
        + ", ".join(f"{100 * e:+.1f}" for e in w.timing_error_frac)
        + " |"
        for w in walks
    ]
    return head + "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sound_side", description=__doc__)
    ap.add_argument("patients", nargs="*", default=list(DEFAULT_PATIENTS))
    ap.add_argument("--cycles", type=int, default=30, help="cycles measured per walk")
    ap.add_argument("--params", choices=sorted(PARAMS), default="start")
    args = ap.parse_args(argv)
    walks = [
        measure(name, mode, args.cycles, PARAMS[args.params])
        for name in args.patients
        for mode in ("reference", "transfemoral")
    ]
    print(table(walks))


if __name__ == "__main__":
    main()
