"""Validated cohorts: every generated patient walks before it joins a cohort.

A draw of sim.patients.generate_patient joins a cohort only if its validation walk passes.
The walk uses the sim's start parameters (sim.params.START_PARAMS, the plant's safe set) in
each requested mode (level, ramp_up, ramp_down by default) for `cycles` cycles after the
plant's warm-up. A draw is rejected, with the first failing rule as its reason, when:

- ``fall``: the walker fell (pelvis below 60 % of leg length) in any mode;
- ``flagged``: more than MAX_FLAGGED_FRACTION of the cycles are flagged (incomplete, a
  missing phase): the FSM cannot segment the gait reliably;
- ``safety`` (level only): a mean peak error at the start set is beyond SAFETY_MARGIN_DEG
  (the session safety bound is 12 deg; a start this far off would reset at once, so tuning
  could not begin). Ramps are not held to it: the target is the level curve, and on a 5 deg
  descent the stance knee stays flexed (STE errors of +10 to +15 deg at the level start set
  are normal there); their start errors are reported in Validation.ramp_start_error_deg;
- ``speed``: the walked speed lies outside SPEED_RANGE_M_S (not a plausible walk).

Rejections are returned with the cohort (validated_cohort), never silently dropped, and
docs/research/tuning.md lists what a standard cohort rejects. The validation also reports what the
walk measured: speed (m/s), walked cadence (steps/min), stride-time CV and start errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

from plant.types import PlantFaultError
from sim.normative import TARGET_PEAK_DEG
from sim.patients import Patient, generate_patient
from sim.peaks import mean_peaks
from sim.plant import SimPlant

VALIDATION_MODES: Final[tuple[str, ...]] = ("level", "ramp_up", "ramp_down")
MAX_FLAGGED_FRACTION: Final[float] = 0.1
SAFETY_MARGIN_DEG: Final[float] = 10.0
"""Largest |start peak error| (deg) accepted: 2 deg inside the 12 deg session safety bound."""
SPEED_RANGE_M_S: Final[tuple[float, float]] = (0.5, 1.6)


@dataclass(frozen=True)
class Validation:
    """Outcome of one patient's validation walk.

    Attributes:
        patient: the patient walked.
        ok: True when every rule passed in every mode.
        reason: None, or "<rule> in <mode>: <detail>" of the first failure.
        speed_m_s: level walking speed (pelvis displacement / time).
        cadence_steps_per_min: walked level cadence (120 / mean stride time).
        stride_cv: coefficient of variation of the level stride time.
        start_error_deg: mean level peak errors (STF, STE, SWF, SWE) at the start set.
        cycles: cycles walked per mode.
        ramp_start_error_deg: per ramp mode, the mean peak errors at the start set.
    """

    patient: Patient
    ok: bool
    reason: str | None
    speed_m_s: float = float("nan")
    cadence_steps_per_min: float = float("nan")
    stride_cv: float = float("nan")
    start_error_deg: tuple[float, ...] = ()
    cycles: int = 0
    ramp_start_error_deg: dict[str, tuple[float, ...]] = field(default_factory=dict)


def validate(
    patient: Patient, cycles: int = 20, modes: tuple[str, ...] = VALIDATION_MODES, seed: int = 0
) -> Validation:
    """Walk `patient` for `cycles` cycles in each mode at the start set; see the module rules."""
    speed = cad = cv = float("nan")
    err: tuple[float, ...] = ()
    ramps: dict[str, tuple[float, ...]] = {}
    for mode in modes:
        plant = SimPlant(patient, mode=mode, seed=seed)
        w = plant._walker
        x0, t0 = float(w.d.qpos[w._qx]), w.t_s
        try:
            walked = plant.walk(cycles)
        except PlantFaultError as fault:  # five falls in a row: the plant refuses to go on
            return Validation(patient, False, f"fall in {mode}: {fault}", speed, cad, cv, err,
                              cycles, ramps)  # fmt: skip
        x1, t1 = float(w.d.qpos[w._qx]), w.t_s
        falls = plant.falls
        flagged = sum(not c.ok for c in walked)
        ang, _ = mean_peaks(walked)
        e = ang - TARGET_PEAK_DEG
        if mode == "level":
            durs = np.array([c.duration_s for c in walked if c.ok])
            if falls == 0 and durs.size:
                speed = (x1 - x0) / max(t1 - t0, 1e-9)
                cad = 120.0 / float(durs.mean())
                cv = float(durs.std() / durs.mean())
            err = tuple(round(float(v), 2) for v in e)
        else:
            ramps[mode] = tuple(round(float(v), 2) for v in e)

        why = None
        if falls:
            why = f"fall in {mode}: {falls} fall(s) in {cycles} cycles"
        elif flagged > MAX_FLAGGED_FRACTION * cycles:
            why = f"flagged in {mode}: {flagged} of {cycles} cycles flagged"
        elif mode == "level" and not np.all(np.abs(e) <= SAFETY_MARGIN_DEG):
            why = f"safety in {mode}: start peak errors {np.round(e, 1).tolist()} deg"
        elif mode == "level" and not (SPEED_RANGE_M_S[0] <= speed <= SPEED_RANGE_M_S[1]):
            why = f"speed in {mode}: {speed:.2f} m/s"
        if why is not None:
            return Validation(patient, False, why, speed, cad, cv, err, cycles, ramps)
    return Validation(patient, True, None, speed, cad, cv, err, cycles, ramps)


@dataclass
class Cohort:
    """Accepted patients (in draw order) and the rejected draws with their reasons."""

    seed: int
    patients: list[Patient] = field(default_factory=list)
    validations: list[Validation] = field(default_factory=list)
    rejected: list[Validation] = field(default_factory=list)


def validated_cohort(
    n: int, seed: int, cycles: int = 20, modes: tuple[str, ...] = VALIDATION_MODES,
    max_draws: int | None = None,
) -> Cohort:  # fmt: skip
    """The first n generated patients of population `seed` that pass validate().

    Draws gen<seed>_0, gen<seed>_1, ... in order; at most max_draws (default 3 n) draws.
    """
    out = Cohort(seed)
    limit = 3 * n if max_draws is None else max_draws
    i = 0
    while len(out.patients) < n and i < limit:
        v = validate(generate_patient(seed, i), cycles, modes)
        (out.validations if v.ok else out.rejected).append(v)
        if v.ok:
            out.patients.append(v.patient)
        i += 1
    return out
