"""Commands from the clinician to a running session engine (thread-safe mailbox).

The manager's thread sets requests; the engine's worker thread reads them between steps and
while it waits (paused, awaiting approval, link lost). An emergency stop is also acted on
directly by the manager (plant.emergency_stop() at once), not only through this mailbox.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from plant.types import ImpedanceParams


@dataclass
class Control:
    """Requests for one session; every access goes through the condition's lock."""

    cond: threading.Condition = field(default_factory=threading.Condition)
    pause: bool = False
    stop: bool = False
    estop: bool = False
    interrupt: bool = False  # server shutdown: end as "interrupted", resumable
    override: ImpedanceParams | None = None
    decision: str | None = None  # "approve" | "reject" while a proposal waits
    approved_params: ImpedanceParams | None = None  # the clinician's edit of the proposal
    actor: str = "system"
    approve_mode: bool | None = None  # a pending change of approve mode
    waits: int = 0  # how many times the worker has waited on this mailbox (an observable)

    def set(self, **fields: object) -> None:
        """Set fields and wake the worker."""
        with self.cond:
            for k, v in fields.items():
                setattr(self, k, v)
            self.cond.notify_all()

    def take(self, name: str) -> Any:
        """Return a pending request (override, decision, approve_mode) and clear it in one
        step under the lock, so a request set meanwhile is kept for the next take, not lost."""
        with self.cond:
            value = getattr(self, name)
            setattr(self, name, None)
            return value

    @property
    def ending(self) -> bool:
        return self.stop or self.estop or self.interrupt

    def wait(self, timeout_s: float) -> None:
        """Sleep up to timeout_s, waking early on any request."""
        with self.cond:
            self.waits += 1
            self.cond.wait(timeout_s)
