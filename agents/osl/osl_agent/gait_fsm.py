"""The 4-phase gait FSM (STF, STE, SWF, SWE) on opensourceleg's StateMachine.

Transitions come from the load cell and the knee angle and velocity (FsmConfig). Times in
state are measured on the agent's sample clock (`t_s` passed to update), not the wall clock,
so the same rules hold when a recorded gait is replayed faster than real time; the SDK
State's own minimum time (wall clock) is therefore left at 0. Each phase also has a timeout
that forces the next phase; forced transitions are counted (the cycle is then flagged).
"""

from __future__ import annotations

from dataclasses import dataclass

from opensourceleg.control.fsm import State, StateMachine

from osl_agent.config import FsmConfig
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
        self.sm.add_transition(st[STE], st[SWF], "ste_timeout", criteria=self._timeout(c.ste_max_s))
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
        self.heel_strike = True

    def update(self, s: Sample) -> int:
        """Advance with one sample; returns the phase this sample belongs to."""
        self.heel_strike = False
        dt = s.t_s - self.t_enter_s
        if self.phase == SWE and dt > self.cfg.swe_max_s:
            self.timed_out = True
        self.sm.update(s=s, dt=dt)
        cur = self.sm.current_state
        phase = PHASES.index(cur.name) if cur is not None else SWE
        if phase != self.phase:
            self.phase, self.t_enter_s = phase, s.t_s
        return self.phase
