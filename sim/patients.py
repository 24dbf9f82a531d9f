"""Virtual patients: body, cadence, prosthetic side, variability, hip strategy, prosthesis.

A Patient is a frozen description; the walker's MJCF is generated from it (sim.model). The
stride-to-stride variability is bounded: per-cycle hip/knee reference offsets of at most
MAX_OFFSET_DEG x variability and period jitter of at most MAX_PERIOD_JITTER x variability,
since larger hip offsets (about 2 deg) made the gait chaotic.

Three kinds of patients:

- PRESETS: six named walkers (unchanged since they were introduced; their sessions are the
  regression baseline).
- HARD_CASES: named corners of the population (heavy_slow, light_fast, high_variability,
  soft_foot_flexed_socket) that the tuner must also handle.
- generated patients: generate_patient(seed, index) draws one patient of the documented
  population (POPULATION) from its own generator seeded by (seed, index), so patient i is the
  same whatever the cohort size. Its name is ``gen<seed>_<index>`` and get_patient resolves
  such names, so a session spec can name a generated patient like a preset.
  The research harness (benchmarks.research.population.validated_cohort) walks every draw
  and rejects those that do not walk; reject reasons are reported, never hidden.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Final, Literal

import numpy as np

from plant.types import outside

MAX_OFFSET_DEG: Final[float] = 0.5
"""Largest per-cycle offset (deg) of an intact joint reference at variability 1."""
MAX_PERIOD_JITTER: Final[float] = 0.02
"""Largest per-cycle relative change of the gait period at variability 1."""
SOUND_SIDES: Final[tuple[str, ...]] = ("reference", "transfemoral")
"""The values of Patient.sound_side."""


class UnknownPatientError(KeyError):
    """A preset name is not known; the message lists the presets."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown patient"


class PatientError(ValueError):
    """A patient field is outside its allowed range; the message names the field."""


@dataclass(frozen=True, slots=True)
class Patient:
    """A simulated person walking with a transfemoral prosthesis.

    Attributes:
        name: preset or generated name.
        body_mass_kg: total mass including the prosthesis (45-130 kg).
        height_m: standing height (1.45-2.05 m); segment lengths scale with it (Winter).
        cadence_steps_per_min: cadence of the gait clock in steps per minute (85-125); the
            clock period is 120 / cadence s. The walked stride is about 10 % longer, since
            terminal swing waits for foot contact (measured per preset in docs/dev/sim.md).
        side: prosthetic side, "left" or "right" (mirrors the 3D view; the sim is planar).
        variability: stride-to-stride variability, 0 (none) to 2; 1 gives reference offsets
            up to MAX_OFFSET_DEG and period jitter up to MAX_PERIOD_JITTER, 2 twice that.
        seed: seed of this patient's stride-to-stride randomness.
        hip_offset_deg: constant offset added to both hip references (deg, flexion +).
        hip_scale: amplitude scale of the hip reference (1 = normal).
        knee_scale: amplitude scale of the intact knee reference.
        ankle_offset_deg: offset of the intact ankle reference (deg, dorsiflexion +).
        prosthesis_mass_scale: mass (and inertia) of the prosthetic shank and foot relative
            to the standard device (0.7-1.5; 1 = 2.2 kg + 0.7 kg at 1.75 m).
        foot_stiffness_scale: stiffness of the passive prosthetic ankle/foot relative to the
            standard foot (0.5-1.6): a compliance difference on the prosthetic side.
        socket_flexion_deg: alignment of the socket: a constant flexion offset of the
            prosthetic thigh reference only (deg, flexion +; -3 to +5).
        p_hip_swing_flexion_deg: extra prosthetic hip flexion during its swing (deg, 0-10;
            None = the walker config's value, 5 deg): how much the patient lifts the
            prosthesis with the hip (a hip strategy).
        sound_side: how the intact (sound) leg walks. "reference" (the default): it tracks
            the normal-gait references at the clock period, as every preset always did, and
            the plant reports no sound-side data. "transfemoral": the sound side of a
            transfemoral user, whose stance is prolonged (docs/dev/sim.md "The sound
            side"); the plant then reports the sound knee and foot load per cycle.
    """

    name: str
    body_mass_kg: float = 75.0
    height_m: float = 1.75
    cadence_steps_per_min: float = 108.0
    side: Literal["left", "right"] = "right"
    variability: float = 0.5
    seed: int = 0
    hip_offset_deg: float = 0.0
    hip_scale: float = 1.0
    knee_scale: float = 1.0
    ankle_offset_deg: float = 0.0
    prosthesis_mass_scale: float = 1.0
    foot_stiffness_scale: float = 1.0
    socket_flexion_deg: float = 0.0
    p_hip_swing_flexion_deg: float | None = None
    sound_side: Literal["reference", "transfemoral"] = "reference"

    def __post_init__(self) -> None:
        swing = self.p_hip_swing_flexion_deg
        for field, lo, hi in (
            ("body_mass_kg", 45.0, 130.0),
            ("height_m", 1.45, 2.05),
            ("cadence_steps_per_min", 85.0, 125.0),
            ("variability", 0.0, 2.0),
            ("hip_offset_deg", -4.0, 4.0),
            ("hip_scale", 0.8, 1.2),
            ("knee_scale", 0.8, 1.2),
            ("ankle_offset_deg", -5.0, 5.0),
            ("prosthesis_mass_scale", 0.7, 1.5),
            ("foot_stiffness_scale", 0.5, 1.6),
            ("socket_flexion_deg", -3.0, 5.0),
            ("p_hip_swing_flexion_deg", 0.0, 10.0),
        ):
            if field == "p_hip_swing_flexion_deg" and swing is None:
                continue
            v = float(getattr(self, field))
            if not (lo <= v <= hi) or not np.isfinite(v):
                raise PatientError(f"Patient.{field}={outside(v, lo, hi)}: choose a value inside")
        if self.side not in ("left", "right"):
            raise PatientError(f"Patient.side={self.side!r}: use 'left' or 'right'")
        if self.sound_side not in SOUND_SIDES:
            raise PatientError(
                f"Patient.sound_side={self.sound_side!r}: use one of "
                + ", ".join(repr(v) for v in SOUND_SIDES)
            )

    @property
    def period_s(self) -> float:
        """Nominal gait cycle (stride) period in s."""
        return 120.0 / self.cadence_steps_per_min

    @property
    def body_weight_n(self) -> float:
        """Body weight in N."""
        return self.body_mass_kg * 9.81


PRESETS: Final[dict[str, Patient]] = {
    p.name: p
    for p in (
        Patient("default"),
        Patient("light_short", body_mass_kg=55.0, height_m=1.58, cadence_steps_per_min=114.0,
                side="left", seed=1),
        Patient("heavy_tall", body_mass_kg=105.0, height_m=1.92, cadence_steps_per_min=102.0,
                seed=2),
        Patient("slow", body_mass_kg=80.0, height_m=1.72, cadence_steps_per_min=94.0,
                variability=0.7, seed=3),
        Patient("fast", body_mass_kg=70.0, height_m=1.80, cadence_steps_per_min=120.0,
                side="left", seed=4),
        Patient("steady", body_mass_kg=68.0, height_m=1.68, variability=0.1, seed=5),
    )
}  # fmt: skip
"""Named presets spanning light/heavy, short/tall and slow/fast walkers."""

HARD_CASES: Final[dict[str, Patient]] = {
    p.name: p
    for p in (
        Patient("heavy_slow", body_mass_kg=118.0, height_m=1.80, cadence_steps_per_min=91.0,
                variability=0.8, seed=11, prosthesis_mass_scale=1.4, hip_scale=0.9),
        Patient("light_fast", body_mass_kg=51.0, height_m=1.52, cadence_steps_per_min=124.0,
                side="left", seed=12, prosthesis_mass_scale=0.8, hip_scale=1.1),
        Patient("high_variability", body_mass_kg=78.0, height_m=1.74,
                cadence_steps_per_min=106.0, variability=2.0, seed=13, hip_offset_deg=1.0),
        Patient("soft_foot_flexed_socket", body_mass_kg=88.0, height_m=1.86,
                cadence_steps_per_min=100.0, seed=14, foot_stiffness_scale=0.55,
                socket_flexion_deg=4.0, p_hip_swing_flexion_deg=8.0),
    )
}  # fmt: skip
"""Named hard corners of the population: heavy and slow with a heavy device, light and
fast, twice the maximum preset variability, a soft foot with a flexed socket alignment."""

SOUND_SIDE_PRESETS: Final[dict[str, Patient]] = {
    p.name: p for p in (Patient("transfemoral_sound", sound_side="transfemoral"),)
}
"""Named walkers whose sound side walks like a transfemoral user's (Patient.sound_side): the
default body; their plant reports the sound knee, so a symmetry target can be offered."""

OFFERED: Final[dict[str, Patient]] = {**PRESETS, **SOUND_SIDE_PRESETS}
"""The named sim patients a clinician may start a session with (the New Session form)."""

_GENERATED = re.compile(r"^gen(\d+)_(\d+)$")


def get_patient(name: str) -> Patient:
    """The preset or hard case called name, or the generated patient ``gen<seed>_<index>``;
    raises UnknownPatientError listing the names."""
    if name in PRESETS:
        return PRESETS[name]
    if name in HARD_CASES:
        return HARD_CASES[name]
    if name in SOUND_SIDE_PRESETS:
        return SOUND_SIDE_PRESETS[name]
    m = _GENERATED.match(name)
    if m:
        return generate_patient(int(m.group(1)), int(m.group(2)))
    raise UnknownPatientError(
        f"unknown patient preset {name!r}: use one of "
        f"{', '.join(sorted(OFFERED) + sorted(HARD_CASES))} or gen<seed>_<index>"
    )


@dataclass(frozen=True, slots=True)
class Range:
    """A closed interval [lo, hi] a generated field is drawn from (uniformly), with units."""

    lo: float
    hi: float
    unit: str
    why: str


POPULATION: Final[dict[str, Range]] = {
    "height_m": Range(1.50, 1.95, "m", "adult range of transfemoral users"),
    "bmi_kg_m2": Range(18.5, 36.0, "kg/m^2", "mass = BMI x height^2, clipped to body_mass_kg"),
    "body_mass_kg": Range(50.0, 120.0, "kg", "the clip applied to BMI x height^2"),
    "cadence_steps_per_min": Range(90.0, 125.0, "steps/min", "slow to brisk (nominal clock)"),
    "variability": Range(0.1, 1.6, "-", "stride-to-stride reference offsets and jitter"),
    "hip_offset_deg": Range(-3.0, 3.0, "deg", "hip strategy: posture (-4 walked, -6 fell)"),
    "hip_scale": Range(0.85, 1.15, "-", "hip strategy: range of motion, sets step length"),
    "knee_scale": Range(0.88, 1.12, "-", "intact knee range of motion"),
    "ankle_offset_deg": Range(-3.0, 3.0, "deg", "intact ankle posture"),
    "prosthesis_mass_scale": Range(0.8, 1.4, "-", "light to heavy device"),
    "foot_stiffness_scale": Range(0.55, 1.5, "-", "prosthetic-side compliance (foot)"),
    "socket_flexion_deg": Range(-2.0, 4.0, "deg", "prosthetic-side alignment (socket)"),
    "p_hip_swing_flexion_deg": Range(2.0, 9.0, "deg", "hip strategy: swing hip hiking"),
}
"""The generated population: every field drawn independently and uniformly from its range
(mass through BMI, so that height and mass stay plausible together). Walking speed is not
drawn: it follows from cadence x step length (hip_scale, height) and is measured by the
validation walk (benchmarks.research.population), which also rejects draws that do not walk."""


def _draw(rng: np.random.Generator, key: str, digits: int = 3) -> float:
    r = POPULATION[key]
    return round(float(rng.uniform(r.lo, r.hi)), digits)


def generate_patient(seed: int, index: int) -> Patient:
    """Patient `index` of population `seed` (name gen<seed>_<index>), independent of the
    cohort size: drawn from np.random.default_rng([seed, index])."""
    if seed < 0 or index < 0:
        raise PatientError(f"generate_patient: seed={seed} and index={index} must be >= 0")
    rng = np.random.default_rng([seed, index, 10])
    height = _draw(rng, "height_m")
    mr = POPULATION["body_mass_kg"]
    mass = round(float(np.clip(_draw(rng, "bmi_kg_m2") * height**2, mr.lo, mr.hi)), 1)
    return Patient(
        name=f"gen{seed}_{index}",
        body_mass_kg=mass,
        height_m=height,
        cadence_steps_per_min=_draw(rng, "cadence_steps_per_min", 1),
        side="left" if rng.random() < 0.5 else "right",
        variability=_draw(rng, "variability", 2),
        seed=int(rng.integers(2**31)),
        hip_offset_deg=_draw(rng, "hip_offset_deg", 2),
        hip_scale=_draw(rng, "hip_scale"),
        knee_scale=_draw(rng, "knee_scale"),
        ankle_offset_deg=_draw(rng, "ankle_offset_deg", 2),
        prosthesis_mass_scale=_draw(rng, "prosthesis_mass_scale"),
        foot_stiffness_scale=_draw(rng, "foot_stiffness_scale"),
        socket_flexion_deg=_draw(rng, "socket_flexion_deg", 2),
        p_hip_swing_flexion_deg=_draw(rng, "p_hip_swing_flexion_deg", 2),
    )


def with_changes(p: Patient, **changes: object) -> Patient:
    """A copy of p with some fields changed (validated)."""
    return replace(p, **changes)  # type: ignore[arg-type]
