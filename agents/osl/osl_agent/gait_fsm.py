"""The 4-phase gait FSM (STF, STE, SWF, SWE) on opensourceleg's StateMachine.

Transitions come from the load cell and the knee angle and velocity (FsmConfig): the rules
of kneetune's simulated controller (sim/fsm.py), with its defaults but for the two load
thresholds (docs/dev/osl-agent.md, "Phase rules"); kneetune's tests/agents/test_fsm_rules.py
drives both with the same samples and holds them equal.
Times in state are measured on the agent's sample clock (`t_s` passed to update), not the
wall clock, so the same rules hold when a recorded gait is replayed faster than real time;
the SDK State's own minimum time (wall clock) is therefore left at 0.

Stance (STF, STE) is left only when the load falls below the toe-off threshold, which is
below the heel-strike threshold (hysteresis); never on a timeout. STF past stf_max_s goes on
to STE; STE past ste_max_s is flagged and held. Swing timeouts: SWF past swf_max_s goes on
to SWE; SWE past swe_max_s is flagged (no heel strike came). Every timeout is counted in
`forced` (once per phase visit) and flags the cycle.

SitDetector, on top of the phases, is the agent's own passive mode (kneetune's walker never
sits): an unloaded, flexed, still knee (sitting, or the leg lifted while seated).
"""

from __future__ import annotations

from dataclasses import dataclass

from opensourceleg.control.fsm import State, StateMachine

from osl_agent.config import FsmConfig, SitConfig
from osl_agent.wire import PHASES

STF, STE, SWF, SWE = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class Sample:
    """One control tick's sensor reading in protocol units."""

    t_s: float
    knee_angle_deg: float
    knee_velocity_deg_s: float
    load_n: float
    """Axial load, compression positive (N)."""


class GaitFsm:
    """Phase detector; update() once per control tick returns the phase index (0..3)."""

    def __init__(self, body_weight_n: float, cfg: FsmConfig) -> None:
        self.cfg = cfg
        self.bw_n = float(body_weight_n)
        self.t_enter_s = 0.0
        self.t_heel_strike_s = 0.0
        self.forced = 0
        self.timed_out = False
        self._held = False
        self.heel_strike = False
        """True on the tick that entered STF (a new gait cycle begins with this sample)."""
        self.states = [State(name=p) for p in PHASES]
        self.sm = StateMachine(states=self.states, initial_state_name="SWE")
        st = self.states
        c = cfg
        bw = self.bw_n
        # the first transition added from a state takes precedence: the rule, then the timeout
        self.sm.add_transition(
            st[SWE], st[STF], "heel_strike",
            criteria=lambda s, dt: dt >= c.swe_min_s and s.load_n > c.heel_strike_bw * bw,
            action=self._on_heel_strike,
        )  # fmt: skip
        self.sm.add_transition(
            st[STF], st[STE], "flexion_peak",
            criteria=lambda s, dt: dt >= c.stf_min_s
            and s.knee_velocity_deg_s < -c.stf_to_ste_vel_deg_s,
        )  # fmt: skip
        self.sm.add_transition(st[STF], st[STE], "stf_timeout", criteria=self._timeout(c.stf_max_s))
        self.sm.add_transition(
            st[STE], st[SWF], "toe_off",
            criteria=lambda s: s.t_s - self.t_heel_strike_s >= c.ste_min_since_hs_s
            and s.load_n < c.ste_to_swf_bw * bw,
        )  # fmt: skip
        self.sm.add_transition(
            st[SWF], st[SWE], "swing_peak",
            criteria=lambda s, dt: dt >= c.swf_min_s and s.knee_angle_deg > c.swf_min_angle_deg
            and s.knee_velocity_deg_s < -c.swf_to_swe_vel_deg_s,
        )  # fmt: skip
        self.sm.add_transition(st[SWF], st[SWE], "swf_timeout", criteria=self._timeout(c.swf_max_s))
        self.sm.start()
        self.phase = SWE

    def _timeout(self, limit_s: float):  # type: ignore[no-untyped-def]
        def criteria(dt: float) -> bool:
            if dt > limit_s:
                self.forced += 1
                return True
            return False

        return criteria

    def _on_heel_strike(self, s: Sample) -> None:
        self.t_heel_strike_s = s.t_s
        self.forced = 0
        self.timed_out = False
        self._held = False
        self.heel_strike = True

    def update(self, s: Sample) -> int:
        """Advance with one sample; returns the phase this sample belongs to."""
        self.heel_strike = False
        dt = s.t_s - self.t_enter_s
        self.sm.update(s=s, dt=dt)
        cur = self.sm.current_state
        phase = PHASES.index(cur.name) if cur is not None else SWE
        if phase != self.phase:
            self.phase, self.t_enter_s = phase, s.t_s
        elif phase == STE and dt > self.cfg.ste_max_s and not self._held:
            self._held = True  # stance held past its timeout: flagged once, never left by it
            self.forced += 1
        elif phase == SWE and dt > self.cfg.swe_max_s and not self.timed_out:
            self.timed_out = True
            self.forced += 1
        return self.phase


class SitDetector:
    """The passive sit mode over the gait phases (the agent's own; kneetune's walker never
    sits).

    Entered when the knee has been unloaded (load below the toe-off threshold), flexed
    beyond sit_min_angle_deg and still (|velocity| below sit_max_vel_deg_s) for sit_enter_s
    while the FSM is in swing; left when the leg is loaded (the FSM in stance) *and* the
    knee is straighter than sit_min_angle_deg: a seated person resting weight on the foot,
    or rising from the chair, is not given the stance spring's pull toward extension at a
    flexed knee (1.73 Nm/deg toward 5 deg is 100 Nm and more beyond 63 deg). It
    starts active: at power-up the knee is passive until it is loaded and extended.
    """

    def __init__(self, body_weight_n: float, fsm: FsmConfig, cfg: SitConfig) -> None:
        self.cfg = cfg
        self._unloaded_n = fsm.ste_to_swf_bw * float(body_weight_n)
        self._since_s: float | None = None
        self.sitting = True

    def update(self, s: Sample, phase: int) -> bool:
        """True while the knee is in sit mode (call after GaitFsm.update with its phase)."""
        c = self.cfg
        if phase in (STF, STE):
            self._since_s = None
            if s.knee_angle_deg < c.sit_min_angle_deg:
                self.sitting = False
            return self.sitting
        still = (
            s.load_n < self._unloaded_n
            and s.knee_angle_deg > c.sit_min_angle_deg
            and abs(s.knee_velocity_deg_s) < c.sit_max_vel_deg_s
        )
        if not still:
            self._since_s = None
        elif self._since_s is None:
            self._since_s = s.t_s
        elif s.t_s - self._since_s >= c.sit_enter_s:
            self.sitting = True
        return self.sitting
