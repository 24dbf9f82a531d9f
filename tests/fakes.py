"""A small scripted fake Plant for fast engine tests (no MuJoCo).

The knee curve of one cycle is a smooth interpolation through five knots: start, the STF
flexion peak, the STE extension minimum, the SWF flexion peak and the SWE minimum. Each peak
angle responds linearly to its phase's parameters around IDEAL (where peaks sit near the
adult normative curve), so a tuner can drive the errors into the target set. Peak times
respond to damping. A script maps a walk call number (1-based) to an action: "link_lost"
(raise LinkLostError until relink() is called), "fault" (raise PlantFaultError), "estop"
(the knee's own stop button: latch and raise EmergencyStopLatchedError), or a dict
{"peak_offset_deg": {"SWF": 15.0}} added to that walk's peaks (to force a safety reset). The
key ("apply", k) with "link_lost" loses the link at the first apply after walk k.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from plant.protocol import Plant
from plant.types import (
    PHASES,
    SAMPLE_RATE_HZ,
    EmergencyStopLatchedError,
    GaitCycle,
    ImpedanceParams,
    LinkLostError,
    ParamBounds,
    PlantDescription,
    PlantFaultError,
)

BOUNDS = ParamBounds(
    lower=((0.5, -5.0, 0.0), (0.5, -5.0, 0.0), (0.05, 40.0, 0.0), (0.05, -10.0, 0.0)),
    upper=((14.0, 25.0, 0.3), (14.0, 20.0, 0.3), (0.6, 80.0, 0.08), (1.5, 20.0, 0.08)),
)
START = ImpedanceParams.from_array(
    [[4.0, 11.0, 0.06], [4.0, 5.0, 0.06], [0.35, 55.0, 0.012], [0.35, 4.0, 0.04]]
)
IDEAL = ImpedanceParams.from_array(
    [[3.0, 15.0, 0.06], [4.0, 7.0, 0.06], [0.35, 50.0, 0.015], [0.3, 4.0, 0.055]]
)
TARGET_PEAK_DEG = np.array([19.3, 7.2, 62.8, 4.2])
TARGET_TIME_FRAC = np.array([0.12, 0.40, 0.72, 0.965])
# d peak / d (K, theta_e, C) per phase, in deg per parameter unit.
GAIN = np.array([[-1.0, 0.8, -20.0], [0.8, 0.9, 10.0], [-10.0, 1.0, -100.0], [1.0, 0.8, -100.0]])
TIME_GAIN_PER_C = np.array([0.4, 0.2, 0.8, 0.4])  # d peak time fraction / d C (per Nm s/deg)


class FakePlant(Plant):
    """Scripted Plant: deterministic given seed; thread-safe apply/reset_to_safe."""

    def __init__(
        self,
        seed: int = 0,
        script: Mapping[Any, Any] | None = None,
        delay_s: float = 0.0,
        noise_deg: float = 0.3,
        period_s: float = 1.1,
        safe_params: ImpedanceParams = START,
    ) -> None:
        self._rng = np.random.default_rng(seed)
        self.script = dict(script or {})
        self.delay_s = delay_s
        self.noise_deg = noise_deg
        self.period_s = period_s
        self._safe = safe_params
        self._lock = threading.Lock()
        self.params = safe_params
        self.applied: list[ImpedanceParams] = []
        self.resets = 0
        self.walk_calls = 0
        self.walked: list[ImpedanceParams] = []  # the parameters each returned cycle ran under
        self.in_walk = False  # True from the entry of a walk() call until it returns
        self.stopped = False
        self.latched = False
        self.stops = self.estops = self.releases = 0
        self.linked = True
        self._cycle = 0
        self._t = 0.0
        self.cycles_per_update = 4  # the engine's default; scripts count groups of these
        self._cycles_in_group = 0
        self._group_action: dict[str, Any] | None = None

    def describe(self) -> PlantDescription:
        return PlantDescription(kind="fake", name="fake", bounds=BOUNDS, safe_params=self._safe)

    def apply(self, params: ImpedanceParams) -> None:
        BOUNDS.check(params)
        if self.latched:
            raise EmergencyStopLatchedError("fake plant latched in emergency stop")
        if self.script.get(("apply", self.walk_calls)) == "link_lost" and self.linked:
            self.script.pop(("apply", self.walk_calls))
            self.linked = False
        if not self.linked:
            raise LinkLostError("fake link lost while applying")
        with self._lock:
            self.params = params
            self.applied.append(params)

    def reset_to_safe(self) -> None:
        with self._lock:
            if self.latched:  # the safe set is held already; the latch stays
                return
            self.params = self._safe
            self.applied.append(self._safe)
            self.resets += 1

    def stop(self) -> None:
        with self._lock:
            self.params = self._safe
            self.stops += 1
        self.stopped = True

    def emergency_stop(self, reason: str = "emergency stop") -> bool:
        with self._lock:
            self.latched = True
            self.params = self._safe
            self.estops += 1
        return True

    def release_emergency_stop(self) -> None:
        with self._lock:
            self.latched = False
            self.params = self._safe
            self.releases += 1

    def is_latched(self) -> bool:
        return self.latched

    def is_linked(self) -> bool:
        return self.linked

    def holds(self) -> ImpedanceParams:
        return self.params

    def relink(self) -> None:
        self.linked = True

    def peaks(self, params: ImpedanceParams) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free peak angles (deg) and peak times (fraction) under params."""
        d = params.to_array() - IDEAL.to_array()
        peak = TARGET_PEAK_DEG + (GAIN * d).sum(axis=1)
        tfrac = TARGET_TIME_FRAC + TIME_GAIN_PER_C * d[:, 2]
        return peak, np.clip(tfrac, [0.05, 0.3, 0.6, 0.9], [0.2, 0.5, 0.8, 0.99])

    def walk(self, n_cycles: int) -> list[GaitCycle]:
        """Walk n cycles. Scripts are keyed by update walk: the k-th group of
        cycles_per_update cycles (the engine walks an update's cycles one call at a time)."""
        self.in_walk = True
        try:
            return self._walk(n_cycles)
        finally:
            self.in_walk = False

    def _walk(self, n_cycles: int) -> list[GaitCycle]:
        first_of_group = self._cycles_in_group == 0
        if first_of_group:
            self.walk_calls += 1
        action = self.script.get(self.walk_calls) if first_of_group else None
        if isinstance(action, dict):
            self._group_action = action
        elif first_of_group:
            self._group_action = None
        if action == "link_lost":
            self.linked = False
        if not self.linked:
            raise LinkLostError("fake link lost")
        if self.latched:
            raise EmergencyStopLatchedError("fake plant latched in emergency stop")
        if action == "fault":
            raise PlantFaultError("fake fault")
        if action == "estop":  # the knee's own stop button
            self.emergency_stop("knee stop button")
            raise EmergencyStopLatchedError("fake knee's own stop button latched")
        if self.delay_s:
            time.sleep(self.delay_s)
        if self.latched:  # latched during this cycle: it is not reported
            raise EmergencyStopLatchedError("fake plant latched in emergency stop")
        offset = np.zeros(4)
        if self._group_action is not None:
            for name, v in self._group_action.get("peak_offset_deg", {}).items():
                offset[PHASES.index(name)] = v
        with self._lock:
            params = self.params
        peak, tfrac = self.peaks(params)
        self._cycles_in_group = (self._cycles_in_group + n_cycles) % self.cycles_per_update
        self.walked.extend([params] * n_cycles)
        return [self._cycle_of(peak + offset, tfrac) for _ in range(n_cycles)]

    def _cycle_of(self, peak: np.ndarray, tfrac: np.ndarray) -> GaitCycle:
        n = round(self.period_s * SAMPLE_RATE_HZ)
        z = np.arange(n) / n
        p = peak + self._rng.normal(0.0, self.noise_deg, 4)
        kz = np.array([0.0, *tfrac, 1.0])
        kv = np.array([8.0, *p, 8.0])
        seg = np.clip(np.searchsorted(kz, z, side="right") - 1, 0, 4)
        w = (z - kz[seg]) / (kz[seg + 1] - kz[seg])
        s = 0.5 - 0.5 * np.cos(np.pi * w)
        angle = kv[seg] + (kv[seg + 1] - kv[seg]) * s
        bounds = np.array([(tfrac[i] + tfrac[i + 1]) / 2 for i in range(3)])
        phase = np.searchsorted(bounds, z, side="right").astype(np.int8)
        t = self._t + np.arange(n) / SAMPLE_RATE_HZ
        self._t += n / SAMPLE_RATE_HZ
        self._cycle += 1
        vel = np.gradient(angle) * SAMPLE_RATE_HZ
        load = np.where(z < 0.6, 700.0, 0.0)
        return GaitCycle(
            index=self._cycle,
            t_s=t,
            knee_angle_deg=angle,
            knee_velocity_deg_s=vel,
            load_n=load,
            phase=phase,
            duration_s=n / SAMPLE_RATE_HZ,
            body_weight_n=735.0,
        )


Craft = Callable[[GaitCycle], GaitCycle]


class CraftedPlant(FakePlant):
    """A FakePlant that reports crafted cycles in place of its next walked ones: each craft
    turns the cycle the fake walked into another (short, long, NaN, huge, out of order...),
    for the plausibility-gate property tests. `crafts` is consumed in order, after `skip`
    normal cycles (so that an out-of-order cycle has a predecessor); with armed=False only
    once a set other than the safe one was applied (a device walks its safe set before the
    session's first set, and the client drops those cycles)."""

    def __init__(self, crafts: list[Craft], skip: int = 2, armed: bool = True, **kw: Any):
        super().__init__(**kw)
        self.crafts = list(crafts)
        self.skip = skip
        self.armed = armed
        self._craft_lock = threading.Lock()

    def apply(self, params: ImpedanceParams) -> None:
        super().apply(params)
        if params != self._safe:
            self.armed = True

    def walk(self, n_cycles: int) -> list[GaitCycle]:
        out = []
        for c in super().walk(n_cycles):
            with self._craft_lock:
                if not self.armed:
                    craft = None
                elif self.skip > 0:
                    self.skip -= 1
                    craft = None
                else:
                    craft = self.crafts.pop(0) if self.crafts else None
            out.append(c if craft is None else craft(c))
        return out

    def remaining(self) -> int:
        with self._craft_lock:
            return len(self.crafts)
