"""Plant-neutral data types shared by every plant: gait cycles, impedance parameters, bounds.

This module imports only numpy, so the device link and the tuner-facing app code can use it
without loading MuJoCo. Units: K in Nm/deg, theta_e in deg, C in Nm s/deg, time in s,
angles in deg, angular velocity in deg/s, load in N.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Final

import numpy as np
from numpy.typing import NDArray

PHASES: Final[tuple[str, str, str, str]] = ("STF", "STE", "SWF", "SWE")
"""The four FSM phases in gait order: stance flexion, stance extension, swing flexion,
swing extension. A phase label in a GaitCycle is the index into this tuple (0..3)."""

PARAM_NAMES: Final[tuple[str, str, str]] = ("k_nm_per_deg", "theta_e_deg", "c_nms_per_deg")
"""The three impedance parameters of one phase, in the order used by every array."""

PARAM_UNITS: Final[Mapping[str, str]] = MappingProxyType(
    {"k_nm_per_deg": "Nm/deg", "theta_e_deg": "deg", "c_nms_per_deg": "Nm s/deg"}
)
"""The unit of each impedance parameter (as its name says)."""

PARAM_SYMBOLS: Final[Mapping[str, str]] = MappingProxyType(
    {"k_nm_per_deg": "K", "theta_e_deg": "θe", "c_nms_per_deg": "C"}
)
"""The symbol a clinician reads for each impedance parameter."""

PARAM_LIMITS: Final[tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = (
    (0.0, 20.0),
    (-10.0, 120.0),
    (0.0, 1.0),
)
"""The envelope no knee plant's parameters leave, per PARAM_NAMES (K Nm/deg, theta_e deg, C
Nm s/deg): what an API can check before it knows the plant. Each plant declares its own,
narrower bounds (describe().bounds), which are checked next."""

SAMPLE_RATE_HZ: Final[float] = 200.0
"""Rate at which a plant reports knee samples in a GaitCycle."""


class PlantError(Exception):
    """Base class of every error a plant raises."""


class OutOfBoundsError(PlantError, ValueError):
    """A parameter set lies outside the plant's declared bounds; it was not applied."""


class LinkLostError(PlantError):
    """The plant stopped answering (heartbeat lost, connection dropped). Tuning must pause;
    a plant that can recover reports it by Plant.is_linked(), polled by the session engine."""


class PlantFaultError(PlantError):
    """The plant reported a fault (device fault code, simulated fall it cannot recover from)."""


class EmergencyStopLatchedError(PlantFaultError):
    """The plant is latched in emergency stop (by kneetune or by the knee's own stop button).

    It holds its safe set and refuses apply() and walk() until a clinician releases it with
    release_emergency_stop(); nothing automatic clears the latch."""


class UnknownPhaseError(PlantError, KeyError):
    """A phase name is not one of STF, STE, SWF, SWE."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else "unknown phase"


def phase_index(name: str) -> int:
    """Index (0..3) of a phase name; raises UnknownPhaseError naming the valid names."""
    try:
        return PHASES.index(name)
    except ValueError:
        raise UnknownPhaseError(f"unknown phase {name!r}: use one of {', '.join(PHASES)}") from None


@dataclass(frozen=True, slots=True)
class PhaseParams:
    """Impedance of one phase: tau = K (theta_e - theta) - C omega."""

    k_nm_per_deg: float
    theta_e_deg: float
    c_nms_per_deg: float

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.k_nm_per_deg, self.theta_e_deg, self.c_nms_per_deg)


@dataclass(frozen=True, slots=True)
class ImpedanceParams:
    """The 12 impedance parameters: one PhaseParams per FSM phase."""

    stf: PhaseParams
    ste: PhaseParams
    swf: PhaseParams
    swe: PhaseParams

    def __getitem__(self, phase: str) -> PhaseParams:
        value: PhaseParams = getattr(self, PHASES[phase_index(phase)].lower())
        return value

    def items(self) -> Iterator[tuple[str, PhaseParams]]:
        for name in PHASES:
            yield name, self[name]

    def to_array(self) -> NDArray[np.float64]:
        """(4, 3) array, rows in PHASES order, columns in PARAM_NAMES order."""
        return np.array([self[p].as_tuple() for p in PHASES], dtype=np.float64)

    @classmethod
    def from_array(cls, a: NDArray[np.float64] | list[list[float]]) -> ImpedanceParams:
        arr = np.asarray(a, dtype=np.float64)
        if arr.shape != (4, 3):
            raise ValueError(f"impedance array must have shape (4, 3), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise OutOfBoundsError("impedance parameters must be finite numbers (no NaN or inf)")
        rows = [PhaseParams(float(r[0]), float(r[1]), float(r[2])) for r in arr]
        return cls(*rows)

    @classmethod
    def from_mapping(cls, m: Mapping[str, Mapping[str, float]]) -> ImpedanceParams:
        """From {"STF": {"k_nm_per_deg": .., "theta_e_deg": .., "c_nms_per_deg": ..}, ...}."""
        for name in m:
            phase_index(name)
        missing = [p for p in PHASES if p not in m]
        if missing:
            raise UnknownPhaseError(f"missing phases {missing}: give all of {', '.join(PHASES)}")
        rows = []
        for p in PHASES:
            unknown = set(m[p]) - set(PARAM_NAMES)
            if unknown:
                raise ValueError(
                    f"{p}: unknown parameter(s) {sorted(unknown)}; use {', '.join(PARAM_NAMES)}"
                )
            try:
                rows.append([float(m[p][k]) for k in PARAM_NAMES])
            except KeyError as e:
                raise ValueError(f"{p}: missing parameter {e.args[0]!r}") from None
        return cls.from_array(np.array(rows))

    def to_mapping(self) -> dict[str, dict[str, float]]:
        return {p: dict(zip(PARAM_NAMES, self[p].as_tuple(), strict=True)) for p in PHASES}

    def replace_phase(self, phase: str, params: PhaseParams) -> ImpedanceParams:
        arr = self.to_array()
        arr[phase_index(phase)] = params.as_tuple()
        return ImpedanceParams.from_array(arr)


def distinct_g(*values: float) -> tuple[str, ...]:
    """The values in %g form with the fewest significant digits (at least 6) at which any two
    that differ also print differently, so that a violation stays visible next to its bound:
    (56.000001, 40, 56) gives ("56.000001", "40", "56"), not "56 outside [40, 56]"."""
    floats = [float(v) for v in values]
    differ = [
        (i, j)
        for i in range(len(floats))
        for j in range(i + 1, len(floats))
        if floats[i] != floats[j] and not (np.isnan(floats[i]) and np.isnan(floats[j]))
    ]
    for digits in range(6, 17):
        texts = tuple(f"{v:.{digits}g}" for v in floats)
        if all(texts[i] != texts[j] for i, j in differ):
            return texts
    return tuple(repr(v) for v in floats)  # shortest round-trip: distinct doubles differ


def shortest(value: float) -> str:
    """value in shortest round-trip form (the digits that read back as exactly this double),
    without a trailing ".0": 56.000001, 1000000, 0.30000000000000004, 1e+300, nan."""
    text = repr(float(value))
    return text.removesuffix(".0")


def outside(value: float, lo: float, hi: float) -> str:
    """ "value outside [lo, hi]" with the real values (shortest), so a violation is never
    hidden by rounding: "56.000001 outside [40, 56]", not "56 outside [40, 56]"."""
    return f"{shortest(value)} outside [{shortest(lo)}, {shortest(hi)}]"


@dataclass(frozen=True, slots=True)
class ParamBounds:
    """Inclusive lower and upper bounds, (4, 3) arrays in PHASES x PARAM_NAMES order."""

    lower: tuple[tuple[float, float, float], ...]
    upper: tuple[tuple[float, float, float], ...]

    def arrays(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return np.array(self.lower, dtype=np.float64), np.array(self.upper, dtype=np.float64)

    def violations(self, params: ImpedanceParams) -> list[str]:
        """Human-readable list of every parameter outside the bounds (empty when inside)."""
        lo, hi = self.arrays()
        a = params.to_array()
        out = []
        for i, p in enumerate(PHASES):
            for j, n in enumerate(PARAM_NAMES):
                v = a[i, j]
                if not (lo[i, j] <= v <= hi[i, j]):
                    out.append(f"{p}.{n}={outside(v, lo[i, j], hi[i, j])}")
        return out

    def check(self, params: ImpedanceParams) -> None:
        """Raise OutOfBoundsError naming every offending field and the allowed range."""
        bad = self.violations(params)
        if bad:
            raise OutOfBoundsError(
                "parameters outside the plant's bounds, not applied: "
                + "; ".join(bad)
                + ". Choose values inside the ranges shown."
            )

    def clamp(self, params: ImpedanceParams) -> ImpedanceParams:
        lo, hi = self.arrays()
        return ImpedanceParams.from_array(np.clip(params.to_array(), lo, hi))

    def to_mapping(self) -> dict[str, dict[str, list[float]]]:
        lo, hi = self.arrays()
        return {
            p: {n: [float(lo[i, j]), float(hi[i, j])] for j, n in enumerate(PARAM_NAMES)}
            for i, p in enumerate(PHASES)
        }


ENVELOPE: Final[ParamBounds] = ParamBounds(
    lower=tuple((k[0], t[0], c[0]) for k, t, c in [PARAM_LIMITS] * len(PHASES)),
    upper=tuple((k[1], t[1], c[1]) for k, t, c in [PARAM_LIMITS] * len(PHASES)),
)
"""PARAM_LIMITS in every phase as bounds: what any knee plant's parameters stay inside, for
parameters judged without their plant (an imported session, app.storage.export)."""


@dataclass(frozen=True, slots=True)
class PlantDescription:
    """What a plant declares about itself (Plant.describe())."""

    kind: str  # "sim", "device", "fake"
    name: str
    bounds: ParamBounds
    safe_params: ImpedanceParams
    sample_rate_hz: float = SAMPLE_RATE_HZ
    capabilities: tuple[str, ...] = ()
    units: Mapping[str, str] = field(
        default_factory=lambda: {
            **PARAM_UNITS,
            "knee_angle_deg": "deg",
            "knee_velocity_deg_s": "deg/s",
            "load_n": "N",
        }
    )


WIRE_FLAGS: Final[tuple[str, ...]] = ("incomplete", "fall", "fault", "missing_phase")
"""Flags a plant (or a device, docs/device-protocol.md section 6) sets on a cycle."""
IMPLAUSIBLE: Final[str] = "implausible"
"""Flag set by the plausibility gate (plant.plausibility) on a cycle it rejected."""
CYCLE_FLAGS: Final[tuple[str, ...]] = (*WIRE_FLAGS, IMPLAUSIBLE)


@dataclass(frozen=True, slots=True)
class GaitCycle:
    """One gait cycle of the prosthetic knee, heel strike to next heel strike.

    All arrays have the same length n (samples at SAMPLE_RATE_HZ):
    - t_s: timestamps in s from the plant's start, strictly increasing;
    - knee_angle_deg: knee flexion in deg (flexion positive);
    - knee_velocity_deg_s: knee angular velocity in deg/s;
    - load_n: axial load (ground reaction force) under the prosthetic foot in N;
    - phase: FSM phase label per sample, an index into PHASES (int8).
    duration_s is the cycle duration in s. flags is a subset of CYCLE_FLAGS; a cycle with
    any flag must not be used for tuning. index counts cycles since the plant started.

    Optional sound-side arrays (None when the plant does not sense the sound leg, e.g. a
    device; otherwise the same length n, on the same ticks as t_s):
    - sound_knee_angle_deg: the sound (intact) knee's flexion in deg;
    - sound_load_n: the axial load under the sound foot in N (its heel strikes and toe-offs
      delimit the sound side's own cycles and stance; tuner.symmetry).
    """

    index: int
    t_s: NDArray[np.float64]
    knee_angle_deg: NDArray[np.float64]
    knee_velocity_deg_s: NDArray[np.float64]
    load_n: NDArray[np.float64]
    phase: NDArray[np.int8]
    duration_s: float
    flags: frozenset[str] = frozenset()
    body_weight_n: float = 0.0
    poses: NDArray[np.float64] | None = None  # optional (frames, bodies, 7) pos+quat for 3D
    sound_knee_angle_deg: NDArray[np.float64] | None = None
    sound_load_n: NDArray[np.float64] | None = None

    @property
    def ok(self) -> bool:
        return not self.flags

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])
