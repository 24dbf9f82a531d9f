"""The Plant interface: the only way the session engine talks to a prosthesis or a simulation.

Stop semantics (docs/device-protocol.md section 7, docs/dev/app.md "Stops"):
- stop(): end of a session. The knee goes to its safe set and stops walking (reporting
  cycles); not latched. Failure cleanup uses it too.
- emergency_stop(): the latched stop. The knee holds its safe set and stops walking; apply()
  and walk() raise EmergencyStopLatchedError until release_emergency_stop().
- release_emergency_stop(): the clinician's explicit release, the only call that clears a
  latch. Nothing automatic (failure cleanup, reconnection, a new session) calls it.
- reset_to_safe(): apply describe().safe_params; it never clears a latch.
- hold(params): end of a successful or stopped session that leaves the knee walking on
  `params` (not latched, not the safe set); returns what the plant reports it holds, or None
  when the plant cannot keep a set (the caller then stops it: its safe set). holds(): what the
  plant reports it holds now.

The eight methods describe() .. is_latched() have no default: every plant implements them.
The other members have a default here, for a plant that has nothing more to say (the way
Gymnasium's Env has a close() that does nothing): a plant inherits them by subclassing Plant
explicitly (class SimPlant(Plant)), and overrides what it supports. Callers call them
plainly, never probe for them; plant.conformance checks them on every implementation.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from plant.types import GaitCycle, ImpedanceParams, PlantDescription

EVERYDAY_SET = "everyday_set"
"""Capability of a plant that stores an everyday parameter set across power cycles
(docs/device-protocol.md section 11): Plant.store_everyday(params) writes it."""


@runtime_checkable
class Plant(Protocol):
    """A prosthesis (real over the device link, or simulated) under FSM impedance control.

    apply() validates against describe().bounds first and raises OutOfBoundsError without
    applying anything when a parameter is outside; out-of-bounds values never reach hardware.
    """

    def describe(self) -> PlantDescription: ...

    def apply(self, params: ImpedanceParams) -> None: ...

    def walk(self, n_cycles: int) -> list[GaitCycle]: ...

    def reset_to_safe(self) -> None: ...

    def stop(self) -> None: ...

    def emergency_stop(self, reason: str = "emergency stop") -> bool:
        """Latch: safe set, no walking. True once the plant confirmed it; False when it could
        not be confirmed yet (a device whose link is down: re-sent on reconnection, before
        anything else). Callable from any thread, idempotent."""
        ...

    def release_emergency_stop(self) -> None:
        """Clear the latch (clinician action only): the knee takes its safe set and may walk
        again. Raises PlantError (LinkLostError for a device) when it cannot be released."""
        ...

    def is_latched(self) -> bool:
        """True while the plant confirms an emergency-stop latch."""
        ...

    # ---- members with a default (override what the plant supports) ----------------------
    def is_linked(self) -> bool:
        """False while the link to the knee is down (tuning pauses; the engine polls it
        until it comes back). Default: True (a plant without a link never loses it)."""
        return True

    def take_faults(self) -> list[dict[str, object]]:
        """The faults, fatal and not, the plant reported since the last call (code, detail,
        fatal), each returned once. Default: [] (a plant that reports none)."""
        return []

    def hold(self, params: ImpedanceParams) -> ImpedanceParams | None:
        """End of a session leaving the knee walking on `params` (bounds-checked; raises
        EmergencyStopLatchedError while latched); returns what the plant then reports it
        holds. Default: None, nothing done: the plant cannot keep a set, and the caller
        stops it instead (plant.protocol.hold)."""
        return None

    def holds(self) -> ImpedanceParams | None:
        """What the plant reports it holds now (its applied set). Default: None (not
        reported)."""
        return None

    def latch_epoch(self) -> int | None:
        """How many emergency stops the plant got so far (counted before each is sent).
        Default: None (not counted)."""
        return None

    def release_latch(self, epoch: int | None) -> None:
        """release_emergency_stop() for the latch of `epoch` emergency stops (None: whatever
        latch). A plant that counts them refuses with EmergencyStopLatchedError when one came
        since, so that a release in flight never undoes a later stop. Default: a plain
        release_emergency_stop() (a plant that overrides that one by calling release_latch
        overrides this one too)."""
        self.release_emergency_stop()

    def store_everyday(self, params: ImpedanceParams) -> ImpedanceParams | None:
        """Write `params` as the everyday set the knee walks on after every power-up
        (capability EVERYDAY_SET) and return the set it reports it stored. Default: None
        (no such store: the set lasts until the knee is switched off)."""
        return None

    @property
    def device_id(self) -> str | None:
        """The id of the physical knee behind the plant (one session per knee). Default:
        None (not a device)."""
        return None

    def close(self) -> None:
        """Release what the plant holds (a link) without sending anything to the knee: a
        latched knee keeps its latch. Idempotent. Default: nothing to release."""
        return None


def hold(plant: Plant, params: ImpedanceParams) -> ImpedanceParams:
    """End a session leaving the knee walking on `params` (docs/dev/app.md "Deploying the
    result"): the plant's hold(), which returns what the plant then reports it holds; a
    plant that cannot keep a set gets a plain stop() and holds its safe set."""
    held = plant.hold(params)
    if held is not None:
        return held
    plant.stop()
    return plant.describe().safe_params
