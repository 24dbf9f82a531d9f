"""The knee's I/O through the opensourceleg SDK: sensor readings in, impedance commands out.

Two sources of readings, one actuator path:
- OslKnee: the real leg. The SDK's Dephy ActPack actuator in impedance mode, the SDK load
  cell and (optionally) the OSL's AS5048B joint encoder, inside opensourceleg's
  OpenSourceLeg robot. Its zeros come from the calibration file (osl_agent.calibration):
  starting it never prompts.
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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from opensourceleg.actuators.base import CONTROL_MODES, ActuatorBase
from opensourceleg.math import ThermalModel

from osl_agent.calibration import Calibration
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
    """The knee actuator: the SDK's DephyActuator (HardwareConfig refuses the others: the SDK
    has no impedance mode for them)."""
    from opensourceleg.actuators.dephy import DephyActuator

    return DephyActuator(
        tag="knee", firmware_version=hw.firmware_version, port=hw.port,
        gear_ratio=hw.gear_ratio, frequency=int(rate_hz), offline=offline,
    )  # fmt: skip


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
    """The real OSL knee: SDK actuator + load cell (+ joint encoder) in an OpenSourceLeg robot.

    offline=True builds the same robot from the SDK's offline devices (constant readings):
    a wiring check of this path without hardware (`--sdk-offline`), not a hardware-free mode
    (ReplayKnee).
    """

    def __init__(self, hw: HardwareConfig, rate_hz: float, offline: bool = False) -> None:
        from opensourceleg.robots.osl import OpenSourceLeg

        self.rate_hz = rate_hz
        self.hw = hw
        self.actuator = make_actuator(hw, rate_hz, offline=offline)
        self.loadcell = _make_loadcell(hw, offline)
        sensors: dict[str, Any] = {"loadcell": self.loadcell}
        self.encoder: Any = None
        if hw.joint_encoder == "as5048b":
            from opensourceleg.sensors.encoder import AS5048B

            self.encoder = AS5048B(tag="joint_encoder_knee", bus=hw.joint_encoder_bus,
                                   A1_adr_pin=hw.joint_encoder_a1, A2_adr_pin=hw.joint_encoder_a2,
                                   offline=offline)  # fmt: skip
            sensors["joint_encoder_knee"] = self.encoder
        self.osl = OpenSourceLeg(tag="osl", actuators={"knee": self.actuator}, sensors=sensors)
        self.out = _ImpedanceOut(self.actuator, hw)
        self.calibration: Calibration | None = None
        """Applied at start(); None: not ready (the controller commands the passive set)."""

    def start(self) -> None:
        """Open the devices, apply the stored calibration, enter impedance mode. Never
        prompts (the SDK's calibrate() and home() do: they run only in `calibrate`)."""
        self.osl.start()
        if self.calibration is not None:
            self._apply(self.calibration)
        self.out.enter()

    def _apply(self, cal: Calibration) -> None:
        # the SDK load cell keeps its zero in _calibration_offset (set by its calibrate(),
        # no public setter in 3.5.0); a stored zero is put there the same way
        self.loadcell._calibration_offset = np.asarray(cal.loadcell_offset, float).reshape(1, 6)
        self.loadcell._is_calibrated = True
        a = self.actuator
        if cal.joint_zero_source == "homing":
            a.set_motor_zero_position(cal.joint_zero_rad)
            return
        # joint encoder: the knee angle it reads fixes the motor zero, so that the actuator's
        # output angle (what impedance mode's equilibrium is relative to) agrees with it
        self.osl.update()
        knee_rad = self.joint_angle_rad(cal.joint_zero_rad)
        out_rad = self.hw.knee_sign * (knee_rad - angle_rad(self.hw.knee_offset_deg))
        raw_motor_rad = a.motor_position + a.motor_zero_position
        a.set_motor_zero_position(raw_motor_rad - out_rad * self.hw.gear_ratio)

    def joint_angle_rad(self, zero_rad: float) -> float:
        """The joint encoder's knee angle (rad, flexion +) relative to `zero_rad`, wrapped
        to (-pi, pi]."""
        d = self.hw.joint_encoder_sign * (float(self.encoder.position) - zero_rad)
        return math.atan2(math.sin(d), math.cos(d))

    def calibrate(self, prompt: Callable[[str], object]) -> tuple[list[float], str, float]:
        """On the stand, interactively: zero the load cell (unloaded), then the joint zero.
        Returns (load-cell offset, joint zero source, joint zero rad)."""
        self.osl.start()
        prompt("Leg on the stand, foot free: nothing may touch the foot. Press Enter.")
        self.loadcell.calibrate()  # the SDK's zeroing (it asks once more itself)
        offset = [float(x) for x in np.asarray(self.loadcell._calibration_offset).ravel()]
        if self.encoder is not None:
            prompt("Hold the knee at full extension and press Enter.")
            self.osl.update()
            return offset, "joint_encoder", float(self.encoder.position)
        # no joint encoder: the SDK's homing drives the knee to its extension stop
        self.osl.home()
        return offset, "homing", float(self.actuator.motor_zero_position)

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
            "(from its certificate); see docs/dev/osl-agent.md"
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
