"""The control loop: one tick reads the knee, checks safety, runs the FSM, commands the
impedance of the current phase (or of the mode that overrides it) and records the gait cycle.

What is commanded, first match wins (`mode`, the tick log's phase column):
- PASSIVE: not ready (no valid calibration): the passive row in every phase;
- HOLD: an emergency stop latched, or a fatal fault since the last release (a parameter set
  or reset_to_safe): the fixed hold row in every phase, whatever phase the FSM detects, so
  a standing patient is never driven into swing flexion; a lost link changes nothing;
- SIT: unloaded, flexed and still (gait_fsm.SitDetector; also at power-up until the leg is
  loaded): the passive row;
- otherwise the phase's row of the set in force.

It runs in the main thread on opensourceleg's SoftRealtimeLoop (its signal handling needs
the main thread) at rate_hz >= 200 Hz. A tick never waits for the network: it takes the
shared state's lock for a few field reads and writes and hands finished cycles and faults to
the network thread through non-blocking callbacks. Parameter sets take effect at heel strike
(the start of STF); stop, emergency stop, reset_to_safe and fatal faults at the next tick.

Safety the agent enforces by itself (protocol `fault` messages, codes as below):
- JOINT_LIMIT (fatal): knee angle outside [knee_min_deg, knee_max_deg];
- CURRENT_LIMIT (fatal): motor current above max_current_ma for current_limit_ms, or the
  SDK's I2t exception (Dephy);
- OVERTEMP: winding above winding_warn_c (non-fatal), above winding_max_c or the SDK's
  ThermalLimitException (fatal);
- TORQUE_LIMIT (non-fatal): the commanded torque K (theta_e - theta) - C omega would exceed
  max_torque_nm; theta_e is clamped so it does not, and the cycle is flagged `fault`.
The first three use the SDK's SafetyManager range checks on the readings. A fatal fault
puts the hold row on at once, stops streaming (state stopped) and holds until its condition
clears and the clinician releases it (a parameter set or reset_to_safe).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from opensourceleg.extras.safety import SafetyDecorators, SafetyManager
from opensourceleg.math import I2tLimitException, ThermalLimitException

from osl_agent.config import AgentConfig
from osl_agent.gait_fsm import STF, GaitFsm, Sample, SitDetector
from osl_agent.knee import Knee, Reading, ReplayKnee
from osl_agent.params import Params
from osl_agent.state import DeviceState
from osl_agent.ticklog import TickLog
from osl_agent.units import SdkImpedance, angle_deg, from_sdk, load_n_from_fz, velocity_deg_s
from osl_agent.wire import PHASES

log = logging.getLogger(__name__)

FaultSink = Callable[[str, str, bool], None]
CycleSink = Callable[[dict[str, Any]], None]


class Checked:
    """The latest reading as properties the SDK's SafetyManager guards with range checks."""

    def __init__(self) -> None:
        self.r = Reading(0.0, 0.0, 0.0, 0.0, 25.0)

    @property
    def knee_angle_deg(self) -> float:
        return angle_deg(self.r.knee_angle_rad)

    @property
    def motor_current_ma(self) -> float:
        return abs(self.r.motor_current_ma)

    @property
    def winding_temperature_c(self) -> float:
        return self.r.winding_temperature_c


@dataclass
class TickStats:
    """Wall-clock period between tick starts and compute time per tick (s)."""

    periods_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    _last: float | None = None
    keep: int = 200_000

    def record(self, start: float, end: float) -> None:
        if self._last is not None and len(self.periods_s) < self.keep:
            self.periods_s.append(start - self._last)
            self.compute_s.append(end - start)
        self._last = start

    def summary(self, target_hz: float) -> dict[str, float]:
        if not self.periods_s:
            return {"ticks": 0}
        p = np.asarray(self.periods_s) * 1e3
        c = np.asarray(self.compute_s) * 1e3
        out = {"ticks": float(len(p) + 1), "target_ms": 1e3 / target_hz}
        out["rate_hz"] = float(1e3 / p.mean())
        for name, x in (("period", p), ("compute", c)):
            out[f"{name}_p50_ms"] = float(np.percentile(x, 50))
            out[f"{name}_p99_ms"] = float(np.percentile(x, 99))
            out[f"{name}_max_ms"] = float(x.max())
        out["late_ticks"] = float(np.sum(p > 1.5e3 / target_hz))
        return out


def format_stats(s: dict[str, float]) -> str:
    if not s.get("ticks"):
        return "no ticks"
    return (
        f"{s['ticks']:.0f} ticks at {s['rate_hz']:.1f} Hz (target {1e3 / s['target_ms']:.0f}): "
        f"period p50 {s['period_p50_ms']:.3f} ms p99 {s['period_p99_ms']:.3f} ms max "
        f"{s['period_max_ms']:.3f} ms; compute p50 {s['compute_p50_ms']:.3f} ms p99 "
        f"{s['compute_p99_ms']:.3f} ms max {s['compute_max_ms']:.3f} ms; "
        f"{s['late_ticks']:.0f} ticks > 1.5 periods"
    )


class Controller:
    def __init__(self, cfg: AgentConfig, knee: Knee, state: DeviceState) -> None:
        self.cfg, self.knee, self.state = cfg, knee, state
        self.dt_s = 1.0 / cfg.rate_hz
        self.fsm = GaitFsm(cfg.body_weight_n, cfg.fsm)
        self.sit = SitDetector(cfg.body_weight_n, cfg.fsm, cfg.sit)
        self.passive, self.hold = cfg.passive(), cfg.hold()
        self.tick_log: TickLog | None = None
        self.last_command: tuple[str, tuple[float, float, float], float] = ("PASSIVE", (0, 0, 0), 0)
        """(mode: a phase name, SIT, HOLD or PASSIVE; (K Nm/deg, theta_e deg, C Nm s/deg)
        after the clamp; torque Nm) of the last tick."""
        self.on_cycle: CycleSink = lambda _c: None
        self.on_fault: FaultSink = lambda _c, _d, _f: None
        self.active_seq, self.active = 0, state.safe
        self.tick_index = 0
        self.t0 = time.monotonic()
        self.stats = TickStats()
        self._buf: list[tuple[float, float, float, float, int]] | None = None
        self._buf_seq = 0
        self._buf_flags: set[str] = set()
        self._over_current_ticks = 0
        self._errors = 0
        self._warned: set[str] = set()
        self.faults: list[tuple[str, bool]] = []
        self.switches: list[tuple[int, int, str]] = []
        """(seq, phase, how) each time the commanded set changed: "heel_strike" or "now"."""
        self.cycles = 0
        self.checked = Checked()
        s = cfg.safety
        self.safety = SafetyManager()
        d = SafetyDecorators
        self.safety.add_safety(
            self.checked, "knee_angle_deg", d.is_within_range(s.knee_min_deg, s.knee_max_deg)
        )
        self.safety.add_safety(
            self.checked, "motor_current_ma", d.is_less_than(s.max_current_ma, equality=True)
        )
        self.safety.add_safety(
            self.checked, "winding_temperature_c", d.is_less_than(s.winding_max_c, equality=True)
        )
        self.safety.start()

    # ---- one tick -------------------------------------------------------------------------
    def tick(self) -> None:
        """One control tick. An unexpected error is a fatal INTERNAL fault (safe set, stopped);
        one that repeats for a whole second of ticks ends the loop (the agent then stops the
        knee)."""
        start = time.perf_counter()
        try:
            self._tick()
            self._errors = 0
        except Exception as e:
            self._errors += 1
            log.exception("control tick failed")
            self._fatal("INTERNAL", f"control tick failed: {type(e).__name__}: {e}")
            if self._errors >= self.cfg.rate_hz:
                raise
            try:
                self._command(self.hold, self.fsm.phase, self.checked.r, "HOLD")
            except Exception:
                log.exception("cannot command the hold set")
        finally:
            self.stats.record(start, time.perf_counter())
            self.tick_index += 1

    def _tick(self) -> None:
        t_s = (
            self.tick_index * self.dt_s
            if isinstance(self.knee, ReplayKnee)
            else time.monotonic() - self.t0
        )
        fault = None
        try:
            r = self.knee.read()
        except ThermalLimitException as e:
            fault = ("OVERTEMP", f"SDK thermal limit: {e}")
        except I2tLimitException as e:
            fault = ("CURRENT_LIMIT", f"SDK I2t limit: {e}")
        if fault is not None:  # no trustworthy reading this tick: hold set on the last one
            self._fatal(*fault)
            self._command(self.hold, self.fsm.phase, self.checked.r, "HOLD")
            self._log(t_s, self.checked.r)
            return
        self.checked.r = r
        s = Sample(
            t_s,
            angle_deg(r.knee_angle_rad),
            velocity_deg_s(r.knee_velocity_rad_s),
            load_n_from_fz(r.fz_n),
        )
        with self.state.lock:
            ready = not self.state.not_ready
        if ready:  # uncalibrated readings are meaningless: no limits, no phases on them
            self._safety(s)
        phase = self.fsm.update(s)
        sitting = self.sit.update(s, phase)
        with self.state.lock:
            imm, self.state.immediate = self.state.immediate, None
            if imm is not None:
                self.active_seq, self.active = imm
                self._buf = None  # a cycle whose parameters changed mid-way is not reported
                self.switches.append((self.active_seq, phase, "now"))
            if self.fsm.heel_strike and self.state.pending is not None:
                (self.active_seq, self.active), self.state.pending = self.state.pending, None
                self.switches.append((self.active_seq, phase, "heel_strike"))
            walking = self.state.state == "walking"
            holding = self.state.fault_hold
            held = self.state.latched or self.state.faulted
        if holding is not None and self._condition_clear(holding, s):
            with self.state.lock:
                self.state.fault_hold = None
        if not ready:
            params, mode = self.passive, "PASSIVE"
        elif held:
            params, mode = self.hold, "HOLD"
        elif sitting:
            params, mode = self.passive, "SIT"
        else:
            params, mode = self.active, PHASES[phase]
        clamped = self._command(params, phase, r, mode)
        if walking and mode not in ("SIT", "PASSIVE"):
            self._record(s, phase, clamped)
        else:
            self._buf = None
        self._log(t_s, r)

    def _log(self, t_s: float, r: Reading) -> None:
        """One tick-log row: the reading in protocol units and the last command."""
        if self.tick_log is None:
            return
        with self.state.lock:
            latched = self.state.latched
        m, cmd, tau = self.last_command
        self.tick_log.write(
            t_s, m, angle_deg(r.knee_angle_rad), velocity_deg_s(r.knee_velocity_rad_s),
            load_n_from_fz(r.fz_n), cmd, tau, r.motor_current_ma, r.winding_temperature_c,
            latched,
        )  # fmt: skip

    def _command(self, params: Params, phase: int, r: Reading, mode: str) -> bool:
        """Impedance of `phase`; theta_e clamped to the torque limit. True when clamped."""
        imp = params.sdk(phase)
        lim = self.cfg.safety.max_torque_nm
        theta_e = imp.theta_e_rad
        tau = imp.torque_nm(r.knee_angle_rad, r.knee_velocity_rad_s)
        clamped = abs(tau) > lim and imp.k_nm_per_rad > 0
        if clamped:
            target = lim if tau > 0 else -lim
            theta_e = (
                r.knee_angle_rad
                + (target + imp.b_nms_per_rad * r.knee_velocity_rad_s) / imp.k_nm_per_rad
            )
            tau = target
        self.knee.command(imp, theta_e)
        sent = SdkImpedance(imp.k_nm_per_rad, theta_e, imp.b_nms_per_rad)
        self.last_command = (mode, from_sdk(sent), tau)
        if isinstance(self.knee, ReplayKnee):
            self.knee.estimate(tau)
        return clamped

    # ---- safety ---------------------------------------------------------------------------
    def _safety(self, s: Sample) -> None:
        c, lim = self.checked, self.cfg.safety
        try:
            c.knee_angle_deg  # noqa: B018 (the SDK's safety decorator raises out of range)
        except ValueError:
            self._fatal(
                "JOINT_LIMIT",
                f"knee {s.knee_angle_deg:.1f} deg outside "
                f"[{lim.knee_min_deg:g}, {lim.knee_max_deg:g}]",
            )
        try:
            c.motor_current_ma  # noqa: B018
            self._over_current_ticks = 0
        except ValueError:
            self._over_current_ticks += 1
            if self._over_current_ticks * self.dt_s * 1e3 >= lim.current_limit_ms:
                self._fatal(
                    "CURRENT_LIMIT",
                    f"motor current {c.r.motor_current_ma:.0f} mA above "
                    f"{lim.max_current_ma:g} mA for {lim.current_limit_ms:g} ms",
                )
        try:
            w = c.winding_temperature_c
            if w > lim.winding_warn_c and "OVERTEMP" not in self._warned:
                self._warned.add("OVERTEMP")
                self._fault("OVERTEMP", f"winding {w:.1f} C above {lim.winding_warn_c:g} C", False)
            elif w < lim.winding_warn_c - 5.0:
                self._warned.discard("OVERTEMP")
        except ValueError:
            self._fatal(
                "OVERTEMP",
                f"winding {c.r.winding_temperature_c:.1f} C above {lim.winding_max_c:g} C",
            )

    def _condition_clear(self, code: str, s: Sample) -> bool:
        lim, r = self.cfg.safety, self.checked.r
        if code == "JOINT_LIMIT":
            return lim.knee_min_deg <= s.knee_angle_deg <= lim.knee_max_deg
        if code == "OVERTEMP":
            return r.winding_temperature_c < lim.winding_warn_c
        if code == "CURRENT_LIMIT":
            return abs(r.motor_current_ma) <= lim.max_current_ma
        return True

    def _fatal(self, code: str, detail: str) -> None:
        with self.state.lock:
            already = self.state.fault_hold == code
        if already:
            return
        log.warning("fatal fault %s: %s; safe parameters, stopped", code, detail)
        self.state.fault_stop(code, detail)
        self._buf = None
        self._fault(code, detail, True)

    def _fault(self, code: str, detail: str, fatal: bool) -> None:
        self.faults.append((code, fatal))
        if self._buf is not None:
            self._buf_flags.add("fault")
        self.on_fault(code, detail, fatal)

    # ---- recording ------------------------------------------------------------------------
    def _record(self, s: Sample, phase: int, clamped: bool) -> None:
        if self.fsm.heel_strike:
            self._finish()
            self._buf, self._buf_seq, self._buf_flags = [], self.active_seq, set()
            self._warned.discard("TORQUE_LIMIT")
        if self._buf is None:
            return  # waiting for the first heel strike
        if clamped:
            self._buf_flags.add("fault")
            if "TORQUE_LIMIT" not in self._warned:
                self._warned.add("TORQUE_LIMIT")
                self._fault(
                    "TORQUE_LIMIT",
                    f"commanded torque clamped to {self.cfg.safety.max_torque_nm:g} Nm",
                    False,
                )
        if self.fsm.forced:
            self._buf_flags.add("incomplete")
        # rounded for the wire: 1 us, 1e-4 deg, 1e-3 deg/s, 1e-2 N (well below sensor noise)
        self._buf.append((round(s.t_s, 6), round(s.knee_angle_deg, 4),
                          round(s.knee_velocity_deg_s, 3), round(s.load_n, 2), phase))  # fmt: skip
        if len(self._buf) * self.dt_s > self.cfg.max_cycle_s:
            self._buf_flags.add("incomplete")
            self._finish()
            self._buf = None  # cut: wait for the next heel strike

    def _finish(self) -> None:
        buf = self._buf
        if not buf or len(buf) < 2:
            return
        flags = set(self._buf_flags)
        phases = {b[4] for b in buf}
        if len(phases) < 4:
            flags.add("missing_phase")
        duration = round(len(buf) * self.dt_s, 6)
        if duration < self.cfg.min_cycle_s or buf[0][4] != STF:
            flags.add("incomplete")
        wire = {
            "param_seq": self._buf_seq,
            "t_s": [b[0] for b in buf], "knee_angle_deg": [b[1] for b in buf],
            "knee_velocity_deg_s": [b[2] for b in buf], "load_n": [b[3] for b in buf],
            "phase": [b[4] for b in buf], "duration_s": duration, "flags": sorted(flags),
            "body_weight_n": self.cfg.body_weight_n,
        }  # fmt: skip
        msg = self.state.add_cycle(wire)
        self.cycles += 1
        self.on_cycle(msg)
