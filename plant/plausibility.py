"""The plausibility gate: every gait cycle (sim or device) is checked here before features.

Pure (numpy only), total: `check_cycle` never raises, whatever the cycle holds (NaN, inf,
huge or ragged arrays, 0 or 1e6 samples, bad labels). It returns the reasons a cycle is
implausible; an empty list means it may be used. The rules are those of
docs/device-protocol.md section 6.1, so that a device maker can meet them:

1. structure: every array 1-D with the same length, at least MIN_SAMPLES samples, at most
   MAX_SAMPLES; phase labels integers 0..3;
2. time: t_s finite and strictly increasing, sample interval within [0.5, 2] x
   1/sample_rate_hz, not before the end of the previous plausible cycle (no out-of-order
   cycles), and not later than the plant's clock can have reached: the start of the first
   plausible cycle (the anchor) plus PACE_MARGIN x its pace (plant s per host s, at least 1,
   measured over plausible cycles only) x the host time since that cycle arrived, plus
   CLOCK_SLACK_S (cycles the plant buffered and sends late are no jump). A clock jump forward
   is that cycle's fault alone: the next cycles are judged against the plausible ones, never
   the jumped one;
3. duration: duration_s finite and consistent with the samples (|n - duration_s x rate| <=
   max(3, 5 % of n)); within [DURATION_MIN_FRACTION, DURATION_MAX_FRACTION] x the patient's
   stride period when it is known, else within [MIN_DURATION_S, MAX_DURATION_S];
4. physical ranges: knee angle within KNEE_ANGLE_RANGE_DEG, knee velocity within
   KNEE_VELOCITY_RANGE_DEG_S, load within LOAD_RANGE_N, every value finite;
5. phase sequence: starts in STF, never goes back (STF -> STE -> SWF -> SWE), and visits
   every phase.

Rules 3 (period) and 5 apply only to cycles the plant did not flag already (a fall or an
incomplete cycle is legitimately short or misses phases; it is never learned from anyway).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from plant.types import PHASES, SAMPLE_RATE_HZ, GaitCycle, distinct_g, outside

MIN_SAMPLES: Final[int] = 40
"""Fewest samples in a cycle (0.2 s at 200 Hz; a real stride lasts 0.8-2 s)."""
MAX_SAMPLES: Final[int] = 2000
"""Most samples in a cycle (10 s at 200 Hz)."""
MIN_DURATION_S: Final[float] = 0.4
MAX_DURATION_S: Final[float] = 4.0
"""Duration range (s) of a cycle when the patient's stride period is unknown."""
DURATION_MIN_FRACTION: Final[float] = 0.4
DURATION_MAX_FRACTION: Final[float] = 2.5
"""Duration range of a cycle as fractions of the patient's stride period."""
KNEE_ANGLE_RANGE_DEG: Final[tuple[float, float]] = (-20.0, 150.0)
"""Physical range of the knee angle (deg, flexion positive)."""
KNEE_VELOCITY_RANGE_DEG_S: Final[tuple[float, float]] = (-2000.0, 2000.0)
"""Physical range of the knee angular velocity (deg/s)."""
LOAD_RANGE_N: Final[tuple[float, float]] = (-1000.0, 10000.0)
"""Physical range of the axial load under the prosthetic foot (N)."""
CLOCK_SLACK_S: Final[float] = 60.0
"""How much more (s) the plant's clock may advance between two cycles than its pace allows."""
PACE_MARGIN: Final[float] = 4.0
"""Factor on the plant's measured pace in the forward-jump rule."""
IMPLAUSIBLE_IN_A_ROW: Final[int] = 3
"""Implausible cycles in a row after which the session engine pauses the session."""


@dataclass(frozen=True, slots=True)
class GateContext:
    """What the gate knows besides the cycle: the stride period (s) of the patient (None when
    unknown), the plant's sample rate (Hz), the end time (s, plant clock) of the previous
    plausible cycle, and for the forward-jump rule the anchor (s, plant clock: the start of
    the first plausible cycle), the host time (s) elapsed since that cycle arrived and the
    plant's pace (plant s per host s; a sim may walk faster than real time). Any of these
    None: the forward-jump rule is skipped."""

    period_s: float | None = None
    sample_rate_hz: float = SAMPLE_RATE_HZ
    prev_end_s: float | None = None
    anchor_s: float | None = None
    elapsed_s: float | None = None
    pace: float | None = None


def _array(x: Any) -> np.ndarray | None:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return None
    return a if a.ndim == 1 else None


def _range(name: str, a: np.ndarray, lo: float, hi: float, unit: str) -> list[str]:
    if not np.all(np.isfinite(a)):
        return [f"{name} holds NaN or inf"]
    if a.size and (a.min() < lo or a.max() > hi):
        low, high, a_lo, a_hi = distinct_g(a.min(), a.max(), lo, hi)
        return [f"{name} {low}..{high} {unit} outside [{a_lo}, {a_hi}] {unit}"]
    return []


def _gap(t0_s: float, ctx: GateContext) -> list[str]:
    """Rule 2's link to the plausible cycles: after the previous one's end, and not after
    where the plant's clock can have reached since the anchor (its pace x the host time)."""
    prev = ctx.prev_end_s
    if prev is None or not np.isfinite(prev):
        return []
    if t0_s <= prev:
        return [f"starts at {t0_s:.4g} s, before the previous cycle ended"]
    anchor, elapsed, pace = ctx.anchor_s, ctx.elapsed_s, ctx.pace
    if anchor is None or elapsed is None or pace is None:
        return []
    if not (np.isfinite(anchor) and np.isfinite(elapsed) and np.isfinite(pace)):
        return []
    reach = anchor + PACE_MARGIN * max(pace, 1.0) * max(elapsed, 0.0) + CLOCK_SLACK_S
    if t0_s > reach:
        return [
            f"starts at {t0_s:.4g} s, after the {reach:.4g} s the plant's clock can have "
            "reached (plant clock jumped forward)"
        ]
    return []


def check_cycle(cycle: GaitCycle, ctx: GateContext | None = None) -> list[str]:
    """Reasons why `cycle` is implausible (empty when it passes every rule). Never raises."""
    try:
        return _check(cycle, ctx or GateContext())
    except Exception as e:  # the gate is total: anything unexpected is itself a reason
        return [f"cycle could not be checked: {type(e).__name__}: {e}"]


def _check(c: GaitCycle, ctx: GateContext) -> list[str]:
    arrays = {
        "t_s": _array(c.t_s),
        "knee_angle_deg": _array(c.knee_angle_deg),
        "knee_velocity_deg_s": _array(c.knee_velocity_deg_s),
        "load_n": _array(c.load_n),
        "phase": _array(c.phase),
    }
    bad = [k for k, a in arrays.items() if a is None]
    if bad:
        return [f"{', '.join(bad)}: not a 1-D numeric array"]
    t, ang, vel, load, ph = (arrays[k] for k in arrays)
    assert t is not None and ang is not None and vel is not None and load is not None
    assert ph is not None
    n = t.size
    if any(a.size != n for a in (ang, vel, load, ph)):
        sizes = ", ".join(f"{k} {a.size}" for k, a in arrays.items() if a is not None)
        return [f"arrays of different lengths ({sizes})"]
    if n < MIN_SAMPLES:
        return [f"{n} samples: fewer than {MIN_SAMPLES}"]
    if n > MAX_SAMPLES:
        return [f"{n} samples: more than {MAX_SAMPLES}"]
    out: list[str] = []
    rate = ctx.sample_rate_hz if np.isfinite(ctx.sample_rate_hz) and ctx.sample_rate_hz > 0 else 1.0
    if not np.all(np.isfinite(t)):
        out.append("t_s holds NaN or inf")
    else:
        dt = np.diff(t)
        if np.any(dt <= 0):
            out.append("t_s not strictly increasing")
        elif dt.min() < 0.5 / rate or dt.max() > 2.0 / rate:
            out.append(
                f"sample interval {dt.min() * 1e3:.3g}..{dt.max() * 1e3:.3g} ms, expected "
                f"{1e3 / rate:.3g} ms"
            )
        out += _gap(float(t[0]), ctx)
    out += _range("knee_angle_deg", ang, *KNEE_ANGLE_RANGE_DEG, "deg")
    out += _range("knee_velocity_deg_s", vel, *KNEE_VELOCITY_RANGE_DEG_S, "deg/s")
    out += _range("load_n", load, *LOAD_RANGE_N, "N")
    labels_ok = bool(np.all(np.isfinite(ph))) and bool(np.all(ph == np.round(ph)))
    if not labels_ok or ph.min() < 0 or ph.max() > len(PHASES) - 1:
        out.append(f"phase labels outside 0..{len(PHASES) - 1}")
        labels_ok = False
    d = float(c.duration_s) if isinstance(c.duration_s, int | float) else float("nan")
    if not np.isfinite(d) or d <= 0:
        out.append(f"duration_s={c.duration_s!r} is not a positive number")
    elif abs(n - d * rate) > max(3.0, 0.05 * n):
        out.append(f"{n} samples do not match duration {d:.4g} s at {rate:g} Hz")
    if c.flags:  # already flagged by the plant: period and phase rules do not apply
        return out
    if np.isfinite(d) and d > 0:
        period = ctx.period_s
        if period is not None and np.isfinite(period) and period > 0:
            lo, hi = DURATION_MIN_FRACTION * period, DURATION_MAX_FRACTION * period
        else:
            lo, hi = MIN_DURATION_S, MAX_DURATION_S
        if not lo <= d <= hi:
            out.append(f"duration {outside(d, lo, hi)} s for this patient")
    if labels_ok:
        seq = ph.astype(np.int64)
        if seq[0] != 0:
            out.append(f"starts in {PHASES[int(seq[0])]}, not STF")
        if np.any(np.diff(seq) < 0):
            out.append("phase sequence goes backwards")
        missing = [PHASES[k] for k in range(len(PHASES)) if not np.any(seq == k)]
        if missing:
            out.append(f"phases {', '.join(missing)} missing")
    return out
