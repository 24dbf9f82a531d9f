"""The sound side: its own gait cycles, its knee's per-phase features, a symmetry target.

A plant that senses the sound (intact) leg reports, per prosthetic cycle, the sound knee
angle (deg) and the load under the sound foot (N) on the prosthetic cycle's ticks
(plant.types.GaitCycle.sound_knee_angle_deg, sound_load_n). Consecutive prosthetic cycles
form one stream; the sound foot's heel strikes and toe-offs in it delimit the sound side's
own cycles (heel strike to heel strike) and stances (heel strike to toe-off).

Heel strike: the sound load rises above LOAD_ON_FRAC of body weight after it was below
LOAD_OFF_FRAC; toe-off: it falls below LOAD_OFF_FRAC after it was above LOAD_ON_FRAC. The
hysteresis keeps a bounce at contact from counting as a step. 15 % BW is the prosthetic
side's heel-strike threshold (sim/fsm.py, docs/dev/sim.md).

The sound knee's per-phase features use the normative feature windows (tuner.normative:
STF max in 0-30 %, STE min from the STF peak to 60 %, SWF max in 50-90 %, SWE min from the
SWF peak to 100 %): the sound leg has no FSM, so its phases are the windows of the curve the
tuner targets.

symmetry_target maps the sound knee's features to a tuner.target.Target: per phase the peak
and timing offsets from the normative extrema are sound minus normative, clipped to
CLINICAL_LIMITS; the clipped fields are reported, never hidden.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tuner.features import PHASES, TimeFeatures, average_time_features
from tuner.normative import window_features
from tuner.target import CLINICAL_LIMITS, PhaseTarget, Target

LOAD_ON_FRAC = 0.15
"""Sound-foot load (fraction of body weight) above which a heel strike is counted."""
LOAD_OFF_FRAC = 0.05
"""Sound-foot load (fraction of body weight) below which a toe-off is counted."""
MIN_SOUND_CYCLES = 4
"""Sound cycles a symmetry target needs at least (the tuner averages 4 cycles per update)."""
GAP_SAMPLES = 1.5
"""A step between samples longer than this many median sample periods breaks the stream."""
DEBOUNCE_S = 0.05
"""A contact state must hold this long (s) for its heel strike or toe-off to count."""


class SymmetryError(ValueError):
    """Sound-side data a symmetry measure cannot be computed from; names why and the fix."""


@dataclass(frozen=True)
class SoundCycle:
    """One sound-side cycle, sound heel strike to the next.

    Attributes:
        t_s: (n,) sample times in s, starting at the heel strike.
        knee_angle_deg: (n,) sound knee flexion in deg.
        duration_s: heel strike to next heel strike in s.
        stance_frac: heel strike to toe-off as a fraction of duration_s.
    """

    t_s: NDArray[np.float64]
    knee_angle_deg: NDArray[np.float64]
    duration_s: float
    stance_frac: float

    def features(self) -> TimeFeatures:
        """The sound knee's extrema in the normative windows (deg, cycle fraction)."""
        z = (self.t_s - self.t_s[0]) / self.duration_s
        return window_features(self.knee_angle_deg, z)


def _streams(
    t_s: Sequence[ArrayLike], knee_deg: Sequence[ArrayLike], load_n: Sequence[ArrayLike]
) -> list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]:
    """The per-cycle arrays joined into contiguous streams (split where samples are missing)."""
    if not (len(t_s) == len(knee_deg) == len(load_n)):
        raise SymmetryError(
            f"got {len(t_s)} time, {len(knee_deg)} knee and {len(load_n)} load arrays; "
            "give one of each per cycle"
        )
    parts = []
    for i, (t, k, ld) in enumerate(zip(t_s, knee_deg, load_n, strict=True)):
        ta, ka, la = (np.asarray(a, dtype=np.float64) for a in (t, k, ld))
        if not (ta.ndim == 1 and ta.shape == ka.shape == la.shape):
            raise SymmetryError(
                f"cycle {i}: t_s, sound knee and sound load have shapes {ta.shape}, "
                f"{ka.shape}, {la.shape}; give three 1-D arrays of one length"
            )
        if not (np.all(np.isfinite(ta)) and np.all(np.isfinite(ka)) and np.all(np.isfinite(la))):
            raise SymmetryError(f"cycle {i}: NaN or inf in the sound-side samples; drop it")
        parts.append((ta, ka, la))
    if not parts:
        return []
    t = np.concatenate([p[0] for p in parts])
    k = np.concatenate([p[1] for p in parts])
    ld = np.concatenate([p[2] for p in parts])
    if t.size < 2:
        return []
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise SymmetryError("sound-side samples are not in time order; give cycles in order")
    cuts = np.flatnonzero(dt > GAP_SAMPLES * float(np.median(dt))) + 1
    return [
        (t[a:b], k[a:b], ld[a:b])
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size], strict=True)
        if b - a > 1
    ]


def _events(
    load: NDArray[np.float64], on_n: float, off_n: float, hold: int
) -> list[tuple[int, str]]:
    """Heel strikes ("hs") and toe-offs ("to") by sample index, with hysteresis; an event
    counts only when the new contact state holds for `hold` samples (a flicker does not)."""
    out: list[tuple[int, str]] = []
    on = bool(load[0] >= on_n)
    for i in range(1, load.size):
        if not on and load[i] > on_n and np.all(load[i : i + hold] > off_n):
            out.append((i, "hs"))
            on = True
        elif on and load[i] < off_n and np.all(load[i : i + hold] < on_n):
            out.append((i, "to"))
            on = False
    return out


def sound_cycles(
    t_s: Sequence[ArrayLike],
    knee_angle_deg: Sequence[ArrayLike],
    load_n: Sequence[ArrayLike],
    body_weight_n: float,
) -> list[SoundCycle]:
    """The sound side's complete cycles in consecutive prosthetic cycles' sound-side arrays.

    Args:
        t_s: per prosthetic cycle its sample times in s (in order).
        knee_angle_deg: per cycle the sound knee flexion in deg, on those samples.
        load_n: per cycle the sound-foot load in N, on those samples.
        body_weight_n: the patient's body weight in N (the load thresholds are fractions).

    Returns:
        Every sound cycle with a heel strike at both ends and one toe-off between; a cycle
        cut by missing samples is left out.
    """
    if not (np.isfinite(body_weight_n) and body_weight_n > 0.0):
        raise SymmetryError(f"body_weight_n={body_weight_n}: give the patient's weight in N")
    out: list[SoundCycle] = []
    for t, k, ld in _streams(t_s, knee_angle_deg, load_n):
        hold = max(1, round(DEBOUNCE_S / float(np.median(np.diff(t)))))
        ev = _events(ld, LOAD_ON_FRAC * body_weight_n, LOAD_OFF_FRAC * body_weight_n, hold)
        for j in range(len(ev) - 2):
            (a, ka), (m, km), (b, kb) = ev[j], ev[j + 1], ev[j + 2]
            if (ka, km, kb) != ("hs", "to", "hs"):
                continue
            dur = float(t[b] - t[a])
            out.append(SoundCycle(t[a:b].copy(), k[a:b].copy(), dur, float(t[m] - t[a]) / dur))
    return out


def stance_fractions(
    t_s: Sequence[ArrayLike], load_n: Sequence[ArrayLike], body_weight_n: float
) -> list[float]:
    """Stance (heel strike to toe-off) as a fraction of each complete cycle, by the same
    load thresholds: for the prosthetic foot's load (GaitCycle.load_n) as for the sound."""
    return [c.stance_frac for c in sound_cycles(t_s, t_s, load_n, body_weight_n)]


@dataclass(frozen=True)
class SymmetryTarget:
    """A symmetry target and what it came from.

    Attributes:
        target: the Target (offsets = sound minus normative, clipped to CLINICAL_LIMITS).
        sound: the sound knee's mean features over the cycles used (deg, cycle fraction).
        wanted: per phase the unclipped offsets {"peak_offset_deg", "timing_offset_frac"}.
        clipped: "PHASE.field" of every offset that CLINICAL_LIMITS clipped.
        n_cycles: sound cycles averaged.
    """

    target: Target
    sound: TimeFeatures
    wanted: dict[str, dict[str, float]]
    clipped: tuple[str, ...] = field(default=())
    n_cycles: int = 0


def symmetry_target(
    cycles: Sequence[SoundCycle],
    normative: TimeFeatures,
    base: Target | None = None,
    min_cycles: int = MIN_SOUND_CYCLES,
) -> SymmetryTarget:
    """The target that makes the prosthetic knee's extrema those of the sound knee.

    Per phase: peak_offset_deg = sound peak - normative peak, timing_offset_frac = sound
    time - normative time, each clipped to CLINICAL_LIMITS (reported in `clipped`). The
    tolerances are those of `base` (the session's current target; default the normative
    tolerances).

    Raises:
        SymmetryError: fewer than min_cycles sound cycles (names how many and the fix).
    """
    if len(cycles) < min_cycles:
        raise SymmetryError(
            f"{len(cycles)} complete sound-side cycles, a symmetry target needs {min_cycles}: "
            "walk a few more cycles with a plant that senses the sound leg"
        )
    sound = average_time_features([c.features() for c in cycles])
    base_t = base if base is not None else Target()
    phases = []
    wanted: dict[str, dict[str, float]] = {}
    clipped: list[str] = []
    for i, name in enumerate(PHASES):
        want = {
            "peak_offset_deg": float(sound.peak_angle_deg[i] - normative.peak_angle_deg[i]),
            "timing_offset_frac": float(sound.peak_time_frac[i] - normative.peak_time_frac[i]),
        }
        wanted[name] = want
        got = {}
        for f, v in want.items():
            lim = CLINICAL_LIMITS[f]
            got[f] = min(max(v, lim.low), lim.high)
            if got[f] != v:
                clipped.append(f"{name}.{f}")
        b = base_t.phases[i]
        phases.append(
            PhaseTarget(peak_tol_deg=b.peak_tol_deg, timing_tol_frac=b.timing_tol_frac, **got)
        )
    return SymmetryTarget(Target(tuple(phases)), sound, wanted, tuple(clipped), len(cycles))
