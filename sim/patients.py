"""Virtual patients: body, cadence, prosthetic side, variability and intact-leg reference.

A Patient is a frozen description; the walker's MJCF is generated from it (sim.model). The
stride-to-stride variability is bounded: per-cycle hip/knee reference offsets of at most
MAX_OFFSET_DEG and period jitter of at most MAX_PERIOD_JITTER, since larger hip offsets
(about 2 deg, SIM_NOTES.md) made the gait chaotic.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Final, Literal

import numpy as np

MAX_OFFSET_DEG: Final[float] = 0.5
"""Largest per-cycle offset (deg) of an intact joint reference at variability 1."""
MAX_PERIOD_JITTER: Final[float] = 0.02
"""Largest per-cycle relative change of the gait period at variability 1."""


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
            terminal swing waits for foot contact (measured per preset in docs/sim.md).
        side: prosthetic side, "left" or "right" (mirrors the 3D view; the sim is planar).
        variability: stride-to-stride variability, 0 (none) to 1 (the bounded maximum).
        seed: seed of this patient's stride-to-stride randomness.
        hip_offset_deg: constant offset added to both hip references (deg, flexion +).
        hip_scale: amplitude scale of the hip reference (1 = normal).
        knee_scale: amplitude scale of the intact knee reference.
        ankle_offset_deg: offset of the intact ankle reference (deg, dorsiflexion +).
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

    def __post_init__(self) -> None:
        for field, lo, hi in (
            ("body_mass_kg", 45.0, 130.0),
            ("height_m", 1.45, 2.05),
            ("cadence_steps_per_min", 85.0, 125.0),
            ("variability", 0.0, 1.0),
            ("hip_offset_deg", -4.0, 4.0),
            ("hip_scale", 0.8, 1.2),
            ("knee_scale", 0.8, 1.2),
            ("ankle_offset_deg", -5.0, 5.0),
        ):
            v = float(getattr(self, field))
            if not (lo <= v <= hi) or not np.isfinite(v):
                raise PatientError(
                    f"Patient.{field}={v:g} outside [{lo:g}, {hi:g}]: choose a value inside"
                )
        if self.side not in ("left", "right"):
            raise PatientError(f"Patient.side={self.side!r}: use 'left' or 'right'")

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


def get_patient(name: str) -> Patient:
    """The preset called name; raises UnknownPatientError listing the presets."""
    try:
        return PRESETS[name]
    except KeyError:
        raise UnknownPatientError(
            f"unknown patient preset {name!r}: use one of {', '.join(sorted(PRESETS))}"
        ) from None


def random_patient(rng: np.random.Generator, name: str | None = None) -> Patient:
    """A random patient inside the ranges that walk (for cohorts)."""
    height = float(rng.uniform(1.55, 1.95))
    bmi = float(rng.uniform(19.0, 30.0))
    mass = float(np.clip(bmi * height**2, 48.0, 120.0))
    return Patient(
        name=name or f"random_{int(rng.integers(1_000_000)):06d}",
        body_mass_kg=round(mass, 1),
        height_m=round(height, 3),
        cadence_steps_per_min=round(float(rng.uniform(96.0, 118.0)), 1),
        side="left" if rng.random() < 0.5 else "right",
        variability=round(float(rng.uniform(0.2, 0.8)), 2),
        seed=int(rng.integers(2**31)),
        hip_offset_deg=round(float(rng.uniform(-1.5, 1.5)), 2),
        hip_scale=round(float(rng.uniform(0.92, 1.08)), 3),
        knee_scale=round(float(rng.uniform(0.92, 1.08)), 3),
        ankle_offset_deg=round(float(rng.uniform(-2.0, 2.0)), 2),
    )


def cohort(n: int, seed: int) -> list[Patient]:
    """n reproducible random patients named cohort<seed>_<i>."""
    rng = np.random.default_rng(seed)
    return [random_patient(rng, name=f"cohort{seed}_{i:03d}") for i in range(n)]


def with_changes(p: Patient, **changes: object) -> Patient:
    """A copy of p with some fields changed (validated)."""
    return replace(p, **changes)  # type: ignore[arg-type]
