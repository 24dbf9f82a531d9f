"""SimPlant: the MuJoCo walker behind the Plant interface (plant.protocol.Plant).

A SimPlant owns one Walker. apply() checks the declared bounds before anything reaches the
knee; walk(n) returns n GaitCycles (flagged ones included, never silently dropped); the
plant runs as fast as it can (pace=None) or paced at a multiple of real time for a live
view. Same patient, mode, seed and parameters give bit-identical cycles.
"""

from __future__ import annotations

import threading
import time
from typing import Final

import numpy as np

from plant.protocol import Plant
from plant.types import (
    EmergencyStopLatchedError,
    GaitCycle,
    ImpedanceParams,
    PlantDescription,
    PlantError,
    PlantFaultError,
)
from sim.fsm import FSMConfig
from sim.params import DEFAULT_BOUNDS, START_PARAMS
from sim.patients import Patient, get_patient
from sim.walker import Walker, WalkerConfig

MODES: Final[dict[str, float]] = {"level": 0.0, "ramp_up": 5.0, "ramp_down": -5.0}
"""Floor slope in deg for each walking mode."""
MAX_FALLS_IN_A_ROW: Final[int] = 5


class SimPlant(Plant):
    """A simulated patient walking with the FSM-IC knee.

    Args:
        patient: a Patient or the name of a preset (sim.patients.PRESETS).
        mode: "level", "ramp_up" or "ramp_down" (a 5 deg slope).
        seed: seed of the stride-to-stride variability (combined with patient.seed).
        pace: None runs as fast as possible; 1.0 real time, 2.0 twice real time.
        record_poses: fill GaitCycle.poses with (frames, bodies, 7) pos+quat at ~29 Hz.
        fsm_config: phase-detection thresholds (sim.fsm.FSMConfig), default as on a device.
        walker_config: intact-side gains and gait-clock settings (sim.walker.WalkerConfig).
    """

    def __init__(
        self,
        patient: Patient | str,
        mode: str = "level",
        seed: int = 0,
        pace: float | None = None,
        record_poses: bool = False,
        fsm_config: FSMConfig | None = None,
        walker_config: WalkerConfig | None = None,
    ) -> None:
        self.patient = get_patient(patient) if isinstance(patient, str) else patient
        if mode not in MODES:
            raise PlantError(f"unknown mode {mode!r}: use one of {', '.join(MODES)}")
        if pace is not None and not (np.isfinite(pace) and pace > 0):
            raise PlantError(f"pace={pace!r} must be a positive speed factor or None")
        self.mode = mode
        self.seed = int(seed)
        self.pace = pace
        self._walker = Walker(
            self.patient,
            slope_deg=MODES[mode],
            seed=self.seed,
            fsm_config=fsm_config,
            config=walker_config,
            record_poses=record_poses,
        )
        self._desc = PlantDescription(
            kind="sim",
            name=f"sim:{self.patient.name}:{mode}",
            bounds=DEFAULT_BOUNDS,
            safe_params=START_PARAMS,
            capabilities=("poses", "pace", "modes", "deterministic"),
        )
        self._params = START_PARAMS
        self._walker.set_impedance(START_PARAMS.to_array())
        self._walker.run(0)
        self._walker.run(1, discard=self._walker.cfg.warmup_cycles - 1)
        self._stopped = False
        self._latched = False
        self._lock = threading.Lock()  # apply and the latch never interleave
        self.commands: list[str] = []  # what the knee was told, in order (the sim's "wire")
        self.received: list[ImpedanceParams] = []  # every set it took, in order (any command)
        self._faults: list[dict[str, object]] = []
        self._fatal: str | None = None

    @property
    def body_names(self) -> list[str]:
        """Names of the bodies in GaitCycle.poses, in order."""
        return list(self._walker.body_names)

    @property
    def params(self) -> ImpedanceParams:
        """The parameters currently applied."""
        return self._params

    @property
    def falls(self) -> int:
        """Falls since the plant was created."""
        return self._walker.falls

    def describe(self) -> PlantDescription:
        return self._desc

    def apply(self, params: ImpedanceParams) -> None:
        """Validate against the bounds (OutOfBoundsError, nothing applied) and apply.

        Thread-safe against a running walk (an emergency stop from another thread takes
        effect at the walker's next 5 ms tick). Raises EmergencyStopLatchedError while latched.
        """
        self._desc.bounds.check(params)
        with self._lock:
            if self._latched:
                raise EmergencyStopLatchedError(
                    "the simulated knee is latched in emergency stop: release it first"
                )
            self._walker.set_impedance(params.to_array())
            self._params = params
            self.commands.append("apply")
            self.received.append(params)

    def walk(self, n_cycles: int) -> list[GaitCycle]:
        """Walk n_cycles gait cycles; flagged cycles (fall, incomplete) are included.

        stop() from another thread ends a walk early: the cycles completed so far are
        returned (the session engine forms no sample from a walk cut short by stop).
        """
        if self._stopped:
            raise PlantError("the sim plant was stopped: create a new SimPlant to walk again")
        self._check_latch()
        if self._fatal is not None:
            detail, self._fatal = self._fatal, None
            raise PlantFaultError(f"simulated knee fault: {detail}")
        if n_cycles < 0:
            raise ValueError(f"n_cycles={n_cycles} must be >= 0")
        out: list[GaitCycle] = []
        falls_row = 0
        wall0, sim0 = time.perf_counter(), self._walker.t_s
        while len(out) < n_cycles and not self._stopped:
            c = self._walker.run(1)[0]
            self._check_latch()  # latched during this cycle: it is not reported
            out.append(c)
            falls_row = falls_row + 1 if "fall" in c.flags else 0
            if falls_row >= MAX_FALLS_IN_A_ROW:
                raise PlantFaultError(
                    f"the simulated patient fell {falls_row} times in a row with these "
                    "parameters; call reset_to_safe() before walking again"
                )
            if self.pace is not None:
                due = wall0 + (self._walker.t_s - sim0) / self.pace
                while not self._stopped and (ahead := due - time.perf_counter()) > 0:
                    time.sleep(min(ahead, 0.05))
        return out

    def _check_latch(self) -> None:
        if self._latched:
            raise EmergencyStopLatchedError(
                "the simulated knee is latched in emergency stop (safe set held, not walking)"
            )

    def reset_to_safe(self) -> None:
        """Apply describe().safe_params (while latched the safe set is already held; the
        latch stays)."""
        if not self._latched:
            self.apply(self._desc.safe_params)

    def stop(self) -> None:
        """Stop the plant on its safe set (idempotent); walk() refuses afterwards."""
        with self._lock:
            self._walker.set_impedance(self._desc.safe_params.to_array())
            self._params = self._desc.safe_params
            self._stopped = True
            self.commands.append("stop")
            self.received.append(self._params)

    def hold(self, params: ImpedanceParams) -> ImpedanceParams:
        """End of a session keeping `params` (bounds-checked): the simulated knee holds them
        (what was applied last), walk() refuses afterwards; returns what it holds. While
        latched the safe set stays (EmergencyStopLatchedError)."""
        self._desc.bounds.check(params)
        with self._lock:
            if self._latched:
                raise EmergencyStopLatchedError(
                    "the simulated knee is latched in emergency stop: release it first"
                )
            self._walker.set_impedance(params.to_array())
            self._params = params
            self._stopped = True
            self.commands.append("hold")
            self.received.append(params)
            return self._params

    def holds(self) -> ImpedanceParams:
        """What the simulated knee holds: the set applied last."""
        return self._params

    def emergency_stop(self, reason: str = "emergency stop") -> bool:
        """Latch at once (any thread): the safe set from the walker's next tick, no further
        cycle reported; apply() and walk() refuse until release_emergency_stop()."""
        with self._lock:
            self._latched = True
            self._walker.set_impedance(self._desc.safe_params.to_array())
            self._params = self._desc.safe_params
            self.commands.append("emergency_stop")
            self.received.append(self._params)
        return True

    def release_emergency_stop(self) -> None:
        """Clear the latch (the clinician's explicit release); the safe set stays applied."""
        self.release_latch(None)

    def latch_epoch(self) -> int:
        """Emergency stops received so far."""
        with self._lock:
            return self.commands.count("emergency_stop")

    def release_latch(self, epoch: int | None) -> None:
        """release_emergency_stop() for the latch of `epoch` e-stops (None: whatever latch);
        EmergencyStopLatchedError, the latch kept, when an emergency stop came since."""
        with self._lock:
            if epoch is not None and epoch != self.commands.count("emergency_stop"):
                raise EmergencyStopLatchedError("an emergency stop came after this release")
            self._latched = False
            self._walker.set_impedance(self._desc.safe_params.to_array())
            self._params = self._desc.safe_params
            self.commands.append("release_emergency_stop")
            self.received.append(self._params)

    def is_latched(self) -> bool:
        return self._latched

    def inject_fault(self, code: str, detail: str, fatal: bool) -> None:
        """A simulated controller fault (test hook, as a device reports one): reported by
        take_faults(); a fatal one also makes the next walk() raise PlantFaultError."""
        with self._lock:
            self._faults.append({"code": code, "detail": detail, "fatal": fatal})
            if fatal:
                self._fatal = f"{code}: {detail}"

    def take_faults(self) -> list[dict[str, object]]:
        """Faults reported since the last call (code, detail, fatal)."""
        with self._lock:
            out, self._faults = self._faults, []
        return out

    def geometry(self) -> list[dict[str, object]]:
        """Shapes of the visible geoms per body, for a 3D view.

        Each item: body (name), type ("sphere", "capsule", "box", "plane"), size (MuJoCo
        half-sizes, m), pos and quat (w, x, y, z) in the body frame, rgba.
        """
        m = self._walker.m
        import mujoco

        gt = mujoco.mjtGeom
        names = {
            gt.mjGEOM_SPHERE: "sphere",
            gt.mjGEOM_CAPSULE: "capsule",
            gt.mjGEOM_BOX: "box",
            gt.mjGEOM_PLANE: "plane",
        }
        out: list[dict[str, object]] = []
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            out.append(
                {
                    "body": m.body(b).name or "world",
                    "type": names.get(int(m.geom_type[g]), "other"),
                    "size": [float(v) for v in m.geom_size[g]],
                    "pos": [float(v) for v in m.geom_pos[g]],
                    "quat": [float(v) for v in m.geom_quat[g]],
                    "rgba": [float(v) for v in m.geom_rgba[g]],
                }
            )
        return out
