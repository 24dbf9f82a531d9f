"""The Plant interface: the only way the session engine talks to a prosthesis or a simulation.

Stop semantics (docs/device-protocol.md section 7, docs/dev/app.md "Stops"):
- stop(): end of a session. The knee goes to its safe set and stops walking (reporting
  cycles); not latched. Failure cleanup uses it too.
- emergency_stop(): the latched stop. The knee holds its safe set and stops walking; apply()
  and walk() raise EmergencyStopLatchedError until release_emergency_stop().
- release_emergency_stop(): the clinician's explicit release, the only call that clears a
  latch. Nothing automatic (failure cleanup, reconnection, a new session) calls it.
- reset_to_safe(): apply describe().safe_params; it never clears a latch.
- hold(params) (optional): end of a successful or stopped session that leaves the knee walking
  on `params` (not latched, not the safe set); returns what the plant reports it holds. A plant
  without it gets stop() (its safe set). holds() (optional): what the plant reports it holds now.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from plant.types import GaitCycle, ImpedanceParams, PlantDescription

EVERYDAY_SET = "everyday_set"
"""Capability of a plant that stores an everyday parameter set across power cycles
(docs/device-protocol.md section 11): store_everyday(params) writes it."""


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


def is_linked(plant: Plant) -> bool:
    """True unless the plant exposes is_linked() and it says the link is down."""
    probe = getattr(plant, "is_linked", None)
    return bool(probe()) if callable(probe) else True


def take_faults(plant: Plant) -> list[dict[str, object]]:
    """Non-fatal and fatal faults the plant reported since the last call (code, detail,
    fatal), for plants that expose take_faults(); [] otherwise."""
    probe = getattr(plant, "take_faults", None)
    return list(probe()) if callable(probe) else []


def hold(plant: Plant, params: ImpedanceParams) -> ImpedanceParams:
    """End a session leaving the knee walking on `params` (docs/dev/app.md "Deploying the
    result"): the plant's own hold(), which returns what the plant then reports it holds; a
    plant without one gets a plain stop() and holds its safe set."""
    probe = getattr(plant, "hold", None)
    if callable(probe):
        held: ImpedanceParams = probe(params)
        return held
    plant.stop()
    return plant.describe().safe_params


def holds(plant: Plant) -> ImpedanceParams | None:
    """What the plant reports it holds now (its applied set), for plants that expose
    holds(); None otherwise."""
    probe = getattr(plant, "holds", None)
    if not callable(probe):
        return None
    held: ImpedanceParams = probe()
    return held


def latch_epoch(plant: Plant) -> int | None:
    """How many emergency stops the plant got (counted before each is sent), for plants that
    expose latch_epoch(); None otherwise."""
    probe = getattr(plant, "latch_epoch", None)
    return int(probe()) if callable(probe) else None


def release_latch(plant: Plant, epoch: int | None) -> None:
    """Release the latch of `epoch` emergency stops: a plant that counts them (release_latch)
    refuses with EmergencyStopLatchedError when one came since, so that a release in flight
    never undoes a later stop; any other plant gets release_emergency_stop()."""
    probe = getattr(plant, "release_latch", None)
    if callable(probe):
        probe(epoch)
    else:
        plant.release_emergency_stop()
