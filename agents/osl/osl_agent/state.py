"""The device state shared by the control loop and the network thread.

Only plain fields change under `lock`, never I/O, so neither side waits on the other for
more than a few microseconds: a slow or lost link cannot stall a control tick. The network
thread decides (accept, refuse, stop); the control loop acts at its next tick (an
immediate set, the pending set at heel strike) and reports cycles and faults.

States (docs/device-protocol.md): idle (no client yet), walking, stopped (safe parameters,
no cycles), estopped (emergency stop latched: only reset_to_safe releases it). A knee that is
not ready (`not_ready`, the reason: no valid calibration) stays idle and refuses sets.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

from osl_agent.params import Params
from osl_agent.wire import CYCLE_BUFFER


class DeviceState:
    def __init__(self, safe: Params, not_ready: str = "") -> None:
        self.lock = threading.Lock()
        self.not_ready = not_ready
        """Why the knee cannot walk ("" when ready): it commands only its passive set."""
        self.safe = safe
        self.state = "idle"
        self.latched = False
        self.applied_seq = 0
        """Last accepted seq (0: the agent's own safe set, after power-up or a stop)."""
        self.params = safe
        self.pending: tuple[int, Params] | None = None
        """Accepted set waiting for the next heel strike."""
        self.immediate: tuple[int, Params] | None = (0, safe)
        """Set the control loop applies at its next tick (stop, reset_to_safe, fault)."""
        self.fault_hold: str | None = None
        """Fatal fault whose condition has not cleared yet: walking cannot resume."""
        self.fault_detail = ""
        self.faulted = False
        """A fatal fault happened since the last release (param set or reset_to_safe): the
        knee holds its hold set."""
        self.next_cycle = 0
        self.buffer: deque[dict[str, Any]] = deque(maxlen=CYCLE_BUFFER)

    # ---- network thread -------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            snap = {
                "state": self.state,
                "latched": self.latched,
                "applied_seq": self.applied_seq,
                "params": self.params.to_wire(),
                "next_cycle": self.next_cycle,
            }
            if self.not_ready:  # optional (docs/device-protocol.md): absent when ready
                snap["not_ready"] = self.not_ready
            return snap

    def begin(self) -> None:
        """A controlling client connected: an idle or stopped knee walks (not after a fatal
        fault until it is released, never out of a latched emergency stop, never while not
        ready)."""
        with self.lock:
            if self.state in ("idle", "stopped") and not self.faulted and not self.not_ready:
                self.state = "walking"

    def accept(self, seq: int, params: Params) -> None:
        """A validated set: applied at the next heel strike; applied_seq answers at once."""
        with self.lock:
            self.pending = (seq, params)
            self.applied_seq, self.params = seq, params
            self.faulted = False
            if self.state in ("idle", "stopped"):
                self.state = "walking"

    def reset_to_safe(self, seq: int) -> None:
        """The safe set under `seq`, now; releases the emergency-stop latch; walks."""
        with self.lock:
            self.pending = None
            self.immediate = (seq, self.safe)
            self.applied_seq, self.params = seq, self.safe
            self.latched = False
            self.faulted = False
            self.state = "walking"

    def halt(self, emergency: bool) -> dict[str, Any]:
        """Stop now on the safe set; an emergency stop latches. Returns state and latch."""
        with self.lock:
            self.latched = self.latched or emergency
            self.state = "estopped" if self.latched else "stopped"
            self.pending = None
            self.immediate = (0, self.safe)
            self.applied_seq, self.params = 0, self.safe
            return {"state": self.state, "latched": self.latched}

    def cycles_between(self, first: int, end: int | None = None) -> list[dict[str, Any]]:
        with self.lock:
            return [
                c for c in self.buffer if c["index"] >= first and (end is None or c["index"] < end)
            ]

    # ---- control loop ---------------------------------------------------------------------
    def fault_stop(self, code: str, detail: str) -> None:
        """A fatal fault: safe set now, stopped (an estop stays estopped), held until clear."""
        with self.lock:
            self.fault_hold, self.fault_detail = code, detail
            self.faulted = True
            if self.state != "estopped":
                self.state = "stopped"
            self.pending = None
            self.immediate = (0, self.safe)
            self.applied_seq, self.params = 0, self.safe

    def add_cycle(self, wire: dict[str, Any]) -> dict[str, Any]:
        """Number a completed cycle, keep it in the ring buffer; returns the message fields."""
        with self.lock:
            msg = {"index": self.next_cycle, **wire}
            self.next_cycle += 1
            self.buffer.append(msg)
            return msg
