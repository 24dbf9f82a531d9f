"""The emulated prosthesis controller loop: walks a Plant one gait cycle at a time.

A real device runs its FSM-IC loop continuously while the patient walks; the emulator does
the same with any Plant (sim.plant.SimPlant in production, a scripted plant in tests) in its
own thread, because MuJoCo stepping is CPU work that must stay off the asyncio loop. An
accepted parameter set takes effect at the next cycle boundary (heel strike), so every
streamed cycle ran entirely under one parameter set, named by its `param_seq`.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from app.device.messages import cycle_to_wire
from app.device.protocol import CYCLE_BUFFER
from plant.protocol import Plant
from plant.types import ImpedanceParams, PlantFaultError

log = logging.getLogger(__name__)

CycleSink = Callable[[dict[str, Any]], None]
FaultSink = Callable[[str, str, bool], None]


class Walker:
    """Thread that walks `plant` while state is "walking" and reports each cycle.

    State machine (states of docs/device-protocol.md): idle -> walking (a client
    connected or a parameter set was accepted) -> stopped / estopped (stop message).
    """

    def __init__(
        self,
        plant: Plant,
        on_cycle: CycleSink,
        on_fault: FaultSink,
        boot_params: ImpedanceParams | None = None,
    ) -> None:
        """boot_params: the set walked after power-up (the everyday set), default the safe set."""
        self.plant = plant
        self.desc = plant.describe()
        self._on_cycle, self._on_fault = on_cycle, on_fault
        self._cond = threading.Condition()
        self.state = "idle"
        self.latched = False
        self.applied_seq = 0  # 0: the device's own set (boot: everyday or safe; stop: safe)
        boot = boot_params or self.desc.safe_params
        self.params: ImpedanceParams = boot
        self._pending: tuple[int, ImpedanceParams] | None = (0, boot)
        self.next_cycle = 0
        self.buffer: deque[dict[str, Any]] = deque(maxlen=CYCLE_BUFFER)
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="device-walker", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout=30)
        self.plant.stop()

    def snapshot(self) -> dict[str, Any]:
        """State, latch, applied sequence, parameters and next cycle index (thread-safe)."""
        with self._cond:
            return {
                "state": self.state,
                "latched": self.latched,
                "applied_seq": self.applied_seq,
                "params": self.params.to_mapping(),
                "next_cycle": self.next_cycle,
            }

    def accept(self, seq: int, params: ImpedanceParams, clear_latch: bool = False) -> int:
        """Queue an (already validated) set for the next cycle; returns the applied seq."""
        with self._cond:
            if clear_latch:
                self.latched = False
            self._pending = (seq, params)
            self.applied_seq, self.params = seq, params
            if self.state != "walking":
                self.state = "walking"
            self._cond.notify_all()
            return seq

    def begin(self) -> None:
        """A controlling client connected: an idle or stopped knee starts walking."""
        with self._cond:
            if self.state in ("idle", "stopped"):
                self.state = "walking"
                self._cond.notify_all()

    def halt(self, emergency: bool) -> None:
        """Stop now: safe parameters, no more cycles; emergency latches until reset."""
        with self._cond:
            self.latched = self.latched or emergency
            self.state = "estopped" if self.latched else "stopped"  # a plain stop keeps a latch
            self._pending = (0, self.desc.safe_params)
            self.applied_seq, self.params = 0, self.desc.safe_params
            self._cond.notify_all()

    def cycles_between(self, first: int, end: int | None = None) -> list[dict[str, Any]]:
        """Buffered cycles with first <= index < end (end None: all newer ones)."""
        with self._cond:
            return [
                c for c in self.buffer if c["index"] >= first and (end is None or c["index"] < end)
            ]

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closing and self.state != "walking" and self._pending is None:
                    self._cond.wait()
                if self._closing:
                    return
                pending, self._pending = self._pending, None
                walking, seq = self.state == "walking", self.applied_seq
            try:
                if pending is not None:  # also while stopped: the safe set goes on at once
                    self.plant.apply(pending[1])
                if not walking:
                    continue
                cycles = self.plant.walk(1)
            except PlantFaultError as e:
                log.warning("plant fault: %s; safe parameters, stopped", e)
                with self._cond:
                    self._pending = (0, self.desc.safe_params)
                    self.applied_seq, self.params = 0, self.desc.safe_params
                    self.state = "stopped"
                self._on_fault("PLANT_FAULT", str(e), True)
                continue
            except Exception as e:  # a crashed walker must surface as a fatal fault
                log.exception("walker failed")
                self._on_fault("INTERNAL", f"{type(e).__name__}: {e}", True)
                with self._cond:
                    self.state = "stopped"
                continue
            with self._cond:
                if self.state != "walking" or self._closing:
                    continue  # stopped during the cycle: it is not reported
                msgs = []
                for c in cycles:
                    msgs.append(cycle_to_wire(c, self.next_cycle, seq))
                    self.next_cycle += 1
                self.buffer.extend(msgs)
            for m in msgs:
                self._on_cycle(m)
