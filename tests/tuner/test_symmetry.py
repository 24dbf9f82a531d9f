"""tuner.symmetry: the sound side's own cycles from the load under its foot, its knee's
per-phase features in the normative windows, and the symmetry target (sound minus normative,
clipped to the clinical limits, the clipped fields named)."""

from __future__ import annotations

import numpy as np
import pytest

from tuner.normative import load_curve, target_time_features
from tuner.symmetry import (
    MIN_SOUND_CYCLES,
    SymmetryError,
    sound_cycles,
    stance_fractions,
    symmetry_target,
)
from tuner.target import CLINICAL_LIMITS, Target

BW_N = 700.0
RATE_HZ = 200.0
CURVE = load_curve("adult_natural")
NORMATIVE = target_time_features(CURVE)


def _stream(
    n_cycles: int,
    period_s: float = 1.1,
    stance: float = 0.62,
    add_deg: float = 0.0,
    shift_frac: float = 0.0,
    start_frac: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sound knee following the normative curve (+add_deg, later by shift_frac) and a foot
    loaded over the first `stance` of each cycle, starting mid-cycle like a prosthetic cycle."""
    t = np.arange(0.0, n_cycles * period_s, 1.0 / RATE_HZ)
    z = (t / period_s + start_frac) % 1.0
    knee = np.interp((z - shift_frac) % 1.0, CURVE.pct / 100.0, CURVE.mean_deg) + add_deg
    load = np.where(z < stance, BW_N, 0.0)
    return t, knee, load


def _per_cycle(t: np.ndarray, *arrays: np.ndarray, chunk: int = 220) -> list[list[np.ndarray]]:
    cuts = range(0, t.size, chunk)
    return [[a[i : i + chunk] for i in cuts] for a in (t, *arrays)]


def test_sound_cycles_are_cut_at_the_sound_heel_strikes() -> None:
    t, knee, load = _stream(8, period_s=1.1, stance=0.62)
    ts, ks, ls = _per_cycle(t, knee, load)
    cycles = sound_cycles(ts, ks, ls, BW_N)
    assert len(cycles) == 7  # the stream starts mid-cycle: 7 complete sound cycles
    for c in cycles:
        assert c.duration_s == pytest.approx(1.1, abs=1.5 / RATE_HZ)
        assert c.stance_frac == pytest.approx(0.62, abs=0.01)
    f = cycles[0].features()
    assert np.allclose(f.peak_angle_deg, NORMATIVE.peak_angle_deg, atol=0.3)
    assert np.allclose(f.peak_time_frac, NORMATIVE.peak_time_frac, atol=0.01)
    assert stance_fractions(ts, ls, BW_N) == pytest.approx([c.stance_frac for c in cycles])


def test_a_load_flicker_is_not_a_step_and_a_gap_drops_the_cycle_across_it() -> None:
    t, knee, load = _stream(6)
    flicker = load.copy()
    i = int(np.flatnonzero(np.diff(load) < 0)[1]) + 1  # a toe-off
    flicker[i - 3 : i - 1] = 0.0  # 10 ms unloaded just before it
    assert len(sound_cycles([t], [knee], [flicker], BW_N)) == len(
        sound_cycles([t], [knee], [load], BW_N)
    )
    keep = (t < 2.0) | (t > 2.5)  # half a second of samples lost
    gapped = sound_cycles([t[keep]], [knee[keep]], [load[keep]], BW_N)
    assert len(gapped) < len(sound_cycles([t], [knee], [load], BW_N))
    assert all(c.duration_s < 1.2 for c in gapped)


def test_the_symmetry_target_is_sound_minus_normative() -> None:
    t, knee, load = _stream(8, add_deg=2.0, shift_frac=0.02)
    cycles = sound_cycles(*_per_cycle(t, knee, load), BW_N)
    base = Target().with_phase("SWF", peak_tol_deg=2.5)
    res = symmetry_target(cycles, NORMATIVE, base)
    assert res.n_cycles == len(cycles) and res.clipped == ()
    for name in ("STF", "STE", "SWF", "SWE"):
        p = res.target.phase(name)
        assert p.peak_offset_deg == pytest.approx(2.0, abs=0.3)
        assert p.timing_offset_frac == pytest.approx(0.02, abs=0.01)
        assert p.peak_offset_deg == res.wanted[name]["peak_offset_deg"]
    assert res.target.phase("SWF").peak_tol_deg == 2.5  # tolerances stay the clinician's


def test_offsets_beyond_the_clinical_limits_are_clipped_and_named() -> None:
    t, knee, load = _stream(8, add_deg=-8.0, shift_frac=-0.08)
    res = symmetry_target(sound_cycles(*_per_cycle(t, knee, load), BW_N), NORMATIVE)
    peak, timing = CLINICAL_LIMITS["peak_offset_deg"], CLINICAL_LIMITS["timing_offset_frac"]
    for name in ("STF", "STE", "SWF", "SWE"):
        assert res.target.phase(name).peak_offset_deg == peak.low
        assert res.target.phase(name).timing_offset_frac == timing.low
        assert res.wanted[name]["peak_offset_deg"] == pytest.approx(-8.0, abs=0.3)
        assert res.wanted[name]["timing_offset_frac"] < timing.low
    assert set(res.clipped) == {
        f"{p}.{f}" for p in ("STF", "STE", "SWF", "SWE")
        for f in ("peak_offset_deg", "timing_offset_frac")
    }  # fmt: skip


def test_too_few_cycles_and_bad_input_are_errors_naming_the_fix() -> None:
    t, knee, load = _stream(MIN_SOUND_CYCLES)  # starts mid-cycle: one cycle short
    cycles = sound_cycles([t], [knee], [load], BW_N)
    assert len(cycles) == MIN_SOUND_CYCLES - 1
    with pytest.raises(SymmetryError, match="needs 4: walk a few more cycles"):
        symmetry_target(cycles, NORMATIVE)
    with pytest.raises(SymmetryError, match="give one of each per cycle"):
        sound_cycles([t], [knee], [], BW_N)
    with pytest.raises(SymmetryError, match="NaN or inf"):
        sound_cycles([t], [np.where(t > 1.0, np.nan, knee)], [load], BW_N)
    with pytest.raises(SymmetryError, match="body_weight_n=0"):
        sound_cycles([t], [knee], [load], 0.0)
    with pytest.raises(SymmetryError, match="not in time order"):
        sound_cycles([t[::-1]], [knee], [load], BW_N)
    assert sound_cycles([], [], [], BW_N) == []
