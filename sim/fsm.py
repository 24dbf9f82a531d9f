"""Phase detection of the FSM impedance controller from knee angle, velocity and load.

These are the rules a device would run at 200 Hz; thresholds are configuration (fractions
of body weight, deg, deg/s, s). The OSL agent (agents/osl/osl_agent/gait_fsm.py) runs the
same rules; tests/agents/test_fsm_rules.py holds the two equal (same phase and timeout count
on every sample, under the sim's defaults and under the agent's). Transitions, in gait order:

- SWE -> STF (heel strike, a new cycle): load > heel_strike_bw * BW after swe_min_s in SWE.
- STF -> STE: knee velocity < -stf_to_ste_vel_deg_s after stf_min_s in STF (flexion peaked).
- STE -> SWF (toe-off): load < ste_to_swf_bw * BW and >= ste_min_since_hs_s since heel
  strike.
- SWF -> SWE: angle > swf_min_angle_deg and velocity < -swf_to_swe_vel_deg_s after swf_min_s.

Stance is left only when the load falls, never on a timeout: STF past stf_max_s goes on to
STE (still stance); STE past ste_max_s stays in STE. Swing has timeouts: SWF past swf_max_s
goes on to SWE; SWE past swe_max_s marks the cycle incomplete (no heel strike came). Every
timeout is counted in `forced` (once per phase visit), which flags the cycle.

The defaults differ from the agent's in the two load thresholds only. The walker's foot
leaves the ground within one 5 ms sample (its load falls from >= 0.34 BW to <= 0.08 BW), so
its toe-off at 0.4 BW comes 1 to 3 samples before the one a device's 0.1 BW finds; the walker's
tuning problem (which phase's parameters move which peak, tests/sim/test_response.py) and
every cohort figure were measured with it. A device needs the hysteresis of the agent's
0.2 BW in / 0.1 BW out (docs/dev/osl-agent.md, "Phase rules"): a person standing at partial
weight bearing, or a noisy load near a threshold, must not flip stance and swing. The
walker never stands still.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

STF: Final[int] = 0
STE: Final[int] = 1
SWF: Final[int] = 2
SWE: Final[int] = 3


@dataclass(frozen=True, slots=True)
class FSMConfig:
    """Transition thresholds of the phase detector (units in the names)."""

    heel_strike_bw: float = 0.15
    swe_min_s: float = 0.05
    stf_min_s: float = 0.05
    stf_to_ste_vel_deg_s: float = 0.0
    ste_to_swf_bw: float = 0.4
    ste_min_since_hs_s: float = 0.25
    swf_min_angle_deg: float = 20.0
    swf_to_swe_vel_deg_s: float = 0.0
    swf_min_s: float = 0.05
    stf_max_s: float = 0.35
    ste_max_s: float = 1.0
    swf_max_s: float = 0.6
    swe_max_s: float = 0.8


class PhaseDetector:
    """Stateful FSM phase detector; call update() once per sample.

    Attributes:
        phase: current phase index (STF=0, STE=1, SWF=2, SWE=3).
        forced: number of timeouts (forced transitions, stance held past ste_max_s) since
            the last heel strike.
        timed_out: True when SWE exceeded its timeout (the cycle cannot complete normally).
    """

    __slots__ = ("_bw", "_cfg", "_held", "forced", "phase", "t_enter", "t_hs", "timed_out")

    def __init__(self, body_weight_n: float, config: FSMConfig | None = None) -> None:
        self._cfg = config or FSMConfig()
        self._bw = float(body_weight_n)
        self.reset(0.0)

    def reset(self, t_s: float, phase: int = SWE) -> None:
        """Restart in `phase` at time t_s (s)."""
        self.phase = phase
        self.t_enter = t_s
        self.t_hs = t_s
        self.forced = 0
        self.timed_out = False
        self._held = False

    def update(self, t_s: float, angle_deg: float, vel_deg_s: float, load_n: float) -> int:
        """Advance the FSM with one sample; returns the phase for this sample."""
        c = self._cfg
        ph = self.phase
        dt = t_s - self.t_enter
        if ph == SWE:
            if dt >= c.swe_min_s and load_n > c.heel_strike_bw * self._bw:
                self.phase, self.t_enter, self.t_hs = STF, t_s, t_s
                self.forced = 0
                self.timed_out = False
                self._held = False
            elif dt > c.swe_max_s and not self.timed_out:
                self.timed_out = True
                self.forced += 1
        elif ph == STF:
            if dt >= c.stf_min_s and vel_deg_s < -c.stf_to_ste_vel_deg_s:
                self.phase, self.t_enter = STE, t_s
            elif dt > c.stf_max_s:
                self.phase, self.t_enter = STE, t_s
                self.forced += 1
        elif ph == STE:
            if t_s - self.t_hs >= c.ste_min_since_hs_s and load_n < c.ste_to_swf_bw * self._bw:
                self.phase, self.t_enter = SWF, t_s
            elif dt > c.ste_max_s and not self._held:
                self._held = True  # stance held: flagged once, never left on a timeout
                self.forced += 1
        elif (
            dt >= c.swf_min_s
            and angle_deg > c.swf_min_angle_deg
            and (vel_deg_s < -c.swf_to_swe_vel_deg_s)
        ):
            self.phase, self.t_enter = SWE, t_s
        elif dt > c.swf_max_s:
            self.phase, self.t_enter = SWE, t_s
            self.forced += 1
        return self.phase
