"""The knee's I/O through the opensourceleg SDK: sensor readings in, impedance commands out.

Two sources of readings, one actuator path:
- OslKnee: the real leg. An SDK actuator (Dephy ActPack by default; Moteus, T-Motor) in
  impedance mode and the SDK load cell, inside opensourceleg's OpenSourceLeg robot.
- ReplayKnee: no hardware. The same SDK actuator class built with offline=True (its
  hardware methods are SDK stubs), with readings replayed from a recorded gait
  (gait/*.csv, made by kneetune's MuJoCo walker, `python -m sim record`). Motor current is
  estimated from the commanded torque and winding temperature comes from the SDK's own
  ThermalModel fed with that current, so the current and thermal limits are exercised too.

Readings are in the SDK's units (rad, rad/s, fz N negative under load, mA, deg C); the
controller converts them (osl_agent.units).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from opensourceleg.actuators.base import CONTROL_MODES, ActuatorBase
from opensourceleg.math import ThermalModel

from osl_agent.config import HardwareConfig
from osl_agent.units import SdkImpedance, angle_rad, fz_from_load_n, velocity_rad_s

GAIT_DIR = Path(__file__).resolve().parents[1] / "gait"
DEFAULT_GAIT = GAIT_DIR / "default_start.csv"


@dataclass(frozen=True, slots=True)
class Reading:
    """One tick's raw reading, SDK units."""

    knee_angle_rad: float
    knee_velocity_rad_s: float
    fz_n: float
    motor_current_ma: float
    winding_temperature_c: float


class Knee(Protocol):
    rate_hz: float

    def start(self) -> None: ...
    def read(self) -> Reading: ...
    def command(self, imp: SdkImpedance, theta_e_rad: float) -> None: ...
    def stop(self) -> None: ...


def make_actuator(hw: HardwareConfig, rate_hz: float, offline: bool) -> ActuatorBase:
    """The knee actuator class the lab uses (imports its extra only when chosen)."""
    freq = int(rate_hz)
    if hw.actuator == "dephy":
        from opensourceleg.actuators.dephy import DephyActuator

        return DephyActuator(tag="knee", port=hw.port, gear_ratio=hw.gear_ratio, frequency=freq,
                             offline=offline)  # fmt: skip
    if hw.actuator == "moteus":
        from opensourceleg.actuators.moteus import MoteusActuator

        return MoteusActuator(tag="knee", gear_ratio=hw.gear_ratio, frequency=freq, offline=offline)
    if hw.actuator == "tmotor":
        from opensourceleg.actuators.tmotor import TMotorServoActuator

        return TMotorServoActuator(tag="knee", gear_ratio=hw.gear_ratio, frequency=freq,
                                   offline=offline)  # fmt: skip
    raise ValueError(f"hardware.actuator={hw.actuator!r}: use dephy, moteus or tmotor")


class _ImpedanceOut:
    """Impedance commands to an SDK actuator; gains are sent only when they change."""

    def __init__(self, actuator: ActuatorBase, hw: HardwareConfig) -> None:
        self.actuator = actuator
        self.sign, self.offset_rad = hw.knee_sign, angle_rad(hw.knee_offset_deg)
        self._gains: tuple[float, float] | None = None
        self.commands = 0

    def enter(self) -> None:
        self.actuator.set_control_mode(CONTROL_MODES.IMPEDANCE)
        self._gains = None

    def command(self, imp: SdkImpedance, theta_e_rad: float) -> None:
        gains = (imp.k_nm_per_rad, imp.b_nms_per_rad)
        if gains != self._gains:
            self.actuator.set_output_impedance(k=gains[0], b=gains[1])
            self._gains = gains
        # the actuator's output angle is sign * (knee angle - offset)
        self.actuator.set_output_position(self.sign * (theta_e_rad - self.offset_rad))
        self.commands += 1


class OslKnee:
    """The real OSL knee: SDK actuator + load cell in an OpenSourceLeg robot.

    offline=True builds the same robot from the SDK's offline devices (constant readings):
    a wiring check of this path without hardware, not a hardware-free mode (ReplayKnee).
    """

    def __init__(
        self, hw: HardwareConfig, rate_hz: float, home: bool = False, offline: bool = False
    ) -> None:
        from opensourceleg.robots.osl import OpenSourceLeg

        self.rate_hz = rate_hz
        self.hw = hw
        self.actuator = make_actuator(hw, rate_hz, offline=offline)
        self.loadcell = _make_loadcell(hw, offline)
        self.osl = OpenSourceLeg(
            tag="osl", actuators={"knee": self.actuator}, sensors={"loadcell": self.loadcell}
        )
        self.out = _ImpedanceOut(self.actuator, hw)
        self._home = home

    def start(self) -> None:
        self.osl.start()
        if self._home:
            self.osl.home()
        self.loadcell.calibrate()
        self.out.enter()

    def read(self) -> Reading:
        self.osl.update()  # actuator.update() raises the SDK's thermal / I2t exceptions
        a = self.actuator
        s, off = self.hw.knee_sign, angle_rad(self.hw.knee_offset_deg)
        return Reading(
            knee_angle_rad=s * a.output_position + off,
            knee_velocity_rad_s=s * a.output_velocity,
            fz_n=float(self.loadcell.fz),
            motor_current_ma=float(a.motor_current),
            winding_temperature_c=float(a.winding_temperature),
        )

    def command(self, imp: SdkImpedance, theta_e_rad: float) -> None:
        self.out.command(imp, theta_e_rad)

    def stop(self) -> None:
        self.osl.stop()


def _make_loadcell(hw: HardwareConfig, offline: bool) -> Any:
    cal = np.asarray(hw.loadcell_calibration, dtype=np.float64)
    if cal.shape != (6, 6):
        raise ValueError(
            "hardware.loadcell_calibration must be the load cell's 6x6 calibration matrix "
            "(from its certificate); see docs/osl-agent.md"
        )
    if hw.loadcell == "dephy":
        from opensourceleg.sensors.loadcell import DephyLoadcellAmplifier

        return DephyLoadcellAmplifier(
            calibration_matrix=cal, tag="loadcell", amp_gain=hw.loadcell_amp_gain,
            exc=hw.loadcell_exc_v, bus=hw.loadcell_bus, offline=offline,
        )  # fmt: skip
    raise ValueError(f"hardware.loadcell={hw.loadcell!r}: use dephy")


@dataclass(frozen=True)
class GaitRecording:
    """A recorded gait (protocol units, compression-positive load), contiguous samples."""

    t_s: NDArray[np.float64]
    knee_angle_deg: NDArray[np.float64]
    knee_velocity_deg_s: NDArray[np.float64]
    load_n: NDArray[np.float64]
    phase: NDArray[np.int8]
    sample_rate_hz: float
    body_weight_n: float
    header: tuple[str, ...]

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) + 1.0 / self.sample_rate_hz

    @classmethod
    def load(cls, path: str | Path = DEFAULT_GAIT) -> GaitRecording:
        """Read a `python -m sim record` CSV (a `# key: value` header, then columns)."""
        lines = Path(path).read_text(encoding="utf-8").splitlines()
        header = tuple(ln[2:] for ln in lines if ln.startswith("# "))
        meta = dict(h.split(": ", 1) for h in header if ": " in h)
        cols = lines[len(header)].split(",")
        want = ["t_s", "knee_angle_deg", "knee_velocity_deg_s", "load_n", "phase"]
        if cols != want:
            raise ValueError(f"{path}: columns {cols}, expected {want}")
        data = np.loadtxt(lines[len(header) + 1 :], delimiter=",", ndmin=2)
        if data.shape[0] < 2 or np.any(np.diff(data[:, 0]) <= 0):
            raise ValueError(f"{path}: need >= 2 samples with increasing t_s")
        return cls(
            t_s=data[:, 0], knee_angle_deg=data[:, 1], knee_velocity_deg_s=data[:, 2],
            load_n=data[:, 3], phase=data[:, 4].astype(np.int8),
            sample_rate_hz=float(meta.get("sample_rate_hz", 200.0)),
            body_weight_n=float(meta.get("body_weight_n", 0.0)), header=header,
        )  # fmt: skip


class ReplayKnee:
    """Hardware-free knee: the SDK's offline actuator, readings replayed from a recording.

    The recording loops; each tick advances the replay clock by 1/rate_hz (s) and the
    reading is interpolated there, so any rate >= 200 Hz works. Motor current (mA) is the
    commanded torque over (gear ratio x the actuator's torque constant); the SDK
    ThermalModel integrates it into a winding temperature (ambient_c sets the room).
    """

    def __init__(
        self,
        hw: HardwareConfig,
        rate_hz: float,
        gait: GaitRecording,
        ambient_c: float = 21.0,
    ) -> None:
        self.rate_hz = rate_hz
        self.gait = gait
        self.actuator = make_actuator(hw, rate_hz, offline=True)
        self.out = _ImpedanceOut(self.actuator, hw)
        mc = self.actuator.MOTOR_CONSTANTS
        self._nm_per_amp_out = hw.gear_ratio * mc.NM_PER_AMP
        self.thermal = ThermalModel(
            motor_constants=mc, actuator_tag="knee", ambient_temperature=ambient_c
        )
        self._t0 = float(gait.t_s[0])
        # one extra point past the last sample: the loop wraps onto the first (a heel strike)
        self._tt = np.append(gait.t_s, gait.t_s[-1] + 1.0 / gait.sample_rate_hz)
        self._cols = [
            np.append(x, x[0]) for x in (gait.knee_angle_deg, gait.knee_velocity_deg_s, gait.load_n)
        ]
        self._tick = 0
        self._current_ma = 0.0
        self.last_torque_nm = 0.0

    def start(self) -> None:
        self.actuator.start()
        self.out.enter()

    def read(self) -> Reading:
        t = self._t0 + math.fmod(self._tick / self.rate_hz, self.gait.duration_s)
        self._tick += 1
        ang, vel, load = (float(np.interp(t, self._tt, c)) for c in self._cols)
        self.thermal.update(dt=1.0 / self.rate_hz, motor_current=self._current_ma)
        return Reading(
            knee_angle_rad=angle_rad(ang),
            knee_velocity_rad_s=velocity_rad_s(vel),
            fz_n=fz_from_load_n(load),
            motor_current_ma=self._current_ma,
            winding_temperature_c=float(self.thermal.winding_temperature),
        )

    def command(self, imp: SdkImpedance, theta_e_rad: float) -> None:
        self.out.command(imp, theta_e_rad)

    def estimate(self, torque_nm: float) -> None:
        """The commanded torque (Nm) of this tick: the offline motor current follows it."""
        self.last_torque_nm = torque_nm
        self._current_ma = abs(torque_nm) / self._nm_per_amp_out * 1000.0

    def stop(self) -> None:
        self.actuator.stop()
