"""Feed the 3D view with the walker's body poses of simulated sessions.

When the 3D view is on, the server's plant factory builds simulated plants with pose
recording and wraps them in PoseTap. The sim computes a cycle much faster than real time, so
the tap builds the plant unpaced and does the pacing itself: it walks one cycle, hands its
pose frames (about 30 per second of gait) to the viewer at once, and then waits the cycle's
duration (divided by the pace) before it reports the cycle. The viewer plays the frames during
that wait, so the walker is seen walking the cycle while it is "walked", and the knee plot
gets the cycle as the 3D view finishes it (no longer one walk behind). Poses do not go over
the bus: 30 messages a second would push the knee cycles out of its replay history.

The tap learns its session id from the plant factory's session_id argument.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

from app.session.plants import PlantFactory, PlantSpec, make_plant
from app.session.specs import SimPlantSpec
from plant.protocol import Plant
from plant.types import GaitCycle, ImpedanceParams, PlantDescription

POSE_RATE_HZ = 29.0  # SimPlant records poses at about this rate


class PoseSink(Protocol):
    def offer(self, session_id: str, bodies: list[str], frames: Any, rate_hz: float) -> None: ...


class PoseTap(Plant):
    """A Plant that delegates to a pose-recording, unpaced SimPlant, offers each cycle's poses
    to a sink and paces the walk itself (pace: multiple of real time; None: unpaced)."""

    def __init__(
        self, plant: Any, session_id: str, sink: PoseSink, pace: float | None = None
    ) -> None:
        self._plant, self.session_id, self._sink = plant, session_id, sink
        self.pace = pace
        self._stopped = threading.Event()

    def describe(self) -> PlantDescription:
        return self._plant.describe()

    def apply(self, params: ImpedanceParams) -> None:
        self._plant.apply(params)

    def walk(self, n_cycles: int) -> list[GaitCycle]:
        out: list[GaitCycle] = []
        rate = POSE_RATE_HZ * (self.pace or 1.0)
        while len(out) < n_cycles and not self._stopped.is_set():
            got: list[GaitCycle] = self._plant.walk(1)
            if not got:
                break
            c = got[0]
            if c.poses is not None:
                self._sink.offer(self.session_id, list(self._plant.body_names), c.poses, rate)
            if self.pace is not None:  # the viewer plays the cycle during this wait
                self._stopped.wait(float(c.duration_s) / self.pace)
            out.append(c)
        return out

    def reset_to_safe(self) -> None:
        self._plant.reset_to_safe()

    def stop(self) -> None:
        self._stopped.set()
        self._plant.stop()

    def emergency_stop(self, reason: str = "emergency stop") -> bool:
        return bool(self._plant.emergency_stop(reason))

    def release_emergency_stop(self) -> None:
        self._plant.release_emergency_stop()

    def is_latched(self) -> bool:
        return bool(self._plant.is_latched())

    def take_faults(self) -> list[dict[str, object]]:
        return list(self._plant.take_faults())

    def hold(self, params: ImpedanceParams) -> ImpedanceParams | None:
        self._stopped.set()
        held: ImpedanceParams | None = self._plant.hold(params)
        return held

    def holds(self) -> ImpedanceParams | None:
        held: ImpedanceParams | None = self._plant.holds()
        return held

    def latch_epoch(self) -> int | None:
        epoch: int | None = self._plant.latch_epoch()
        return epoch

    def release_latch(self, epoch: int | None) -> None:
        self._plant.release_latch(epoch)

    def geometry(self) -> list[dict[str, object]]:
        return self._plant.geometry()


def tapping_factory(
    sink_of: Callable[[], PoseSink | None], base: PlantFactory | None = None
) -> PlantFactory:
    """A plant factory that, while a viewer exists, builds sim plants with pose recording
    (as app.session.plants.make_plant does, plus record_poses) wrapped in PoseTap; otherwise it
    defers to base (default make_plant)."""
    fallback: PlantFactory = base or make_plant

    def make(spec: PlantSpec, patient: dict[str, Any], mode: str, seed: int, sid: str) -> Plant:
        sink = sink_of()
        if base is not None or sink is None or not sid or not isinstance(spec, SimPlantSpec):
            return fallback(spec, patient, mode, seed, sid)
        unpaced = spec.model_copy(update={"pace": None})
        plant = make_plant(unpaced, patient, mode, seed, sid, record_poses=True)
        return PoseTap(plant, sid, sink, pace=spec.pace)

    return make
