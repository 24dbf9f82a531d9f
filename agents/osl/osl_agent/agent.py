"""The agent: knee I/O + control loop (main thread) + protocol server (its own thread)."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from pathlib import Path

from osl_agent.config import AgentConfig
from osl_agent.controller import Controller
from osl_agent.everyday import Everyday
from osl_agent.knee import Knee
from osl_agent.rtloop import PhaseLockedLoop
from osl_agent.server import AgentServer, Audit
from osl_agent.state import DeviceState
from osl_agent.ticklog import TickLog

log = logging.getLogger(__name__)


class Agent:
    def __init__(
        self,
        cfg: AgentConfig,
        knee: Knee,
        pairing_key: str,
        host: str = "127.0.0.1",
        port: int = 8765,
        audit_path: str | Path | None = None,
        not_ready: str = "",
        tick_log: str | Path | None = None,
        everyday_path: str | Path | None = None,
    ) -> None:
        """everyday_path: the file of the knee's everyday set (capability everyday_set: it
        walks on it after power-up); None: no such capability."""
        self.cfg, self.knee = cfg, knee
        self.state = DeviceState(cfg.safe(), not_ready=not_ready)
        everyday = None if everyday_path is None else Everyday(everyday_path, cfg.declared_bounds())
        if everyday is not None:
            everyday.boot(self.state)
        self.controller = Controller(cfg, knee, self.state)
        if tick_log is not None:
            self.controller.tick_log = TickLog(tick_log, flush_every=int(cfg.rate_hz))
        self.server = AgentServer(
            self.state, cfg.declared_bounds(), pairing_key, cfg.device_id, cfg.rate_hz,
            host=host, port=port, audit=Audit(audit_path), everyday=everyday,
        )  # fmt: skip
        self.controller.on_cycle = self.server.post_cycle
        self.controller.on_fault = self.server.post_fault
        self.skipped_ticks = 0

    def start(self) -> Agent:
        """Knee started, one tick commanded (the passive set: the knee is passive until it is
        loaded, or while not ready), then the server listens."""
        # a thread switch at most every 1 ms (default 5): the network thread's JSON work
        # cannot hold the control loop off the interpreter for a whole 5 ms period
        sys.setswitchinterval(0.001)
        self.knee.start()
        self.controller.tick()  # commanded before anyone can connect
        self.server.start()
        return self

    def run(
        self,
        speed: float = 1.0,
        max_ticks: int | None = None,
        should_stop: Callable[[], bool] | None = None,
        report: bool = False,
    ) -> None:
        """The control loop on the SDK's soft real-time loop (osl_agent.rtloop), at
        rate_hz x speed ticks per wall-clock second.

        speed > 1 only makes sense for a replayed gait (the sample clock runs at rate_hz).
        Must run in the main thread (the SDK loop installs signal handlers); SIGINT/SIGTERM
        end it cleanly.
        """
        loop = PhaseLockedLoop(dt=1.0 / (self.cfg.rate_hz * speed), report=report)
        n = 0
        for _t in loop:
            self.controller.tick()
            n += 1
            if (max_ticks is not None and n >= max_ticks) or (
                should_stop is not None and should_stop()
            ):
                loop.stop()
        self.skipped_ticks = loop.skipped

    def close(self) -> None:
        """Safe set commanded, then the knee and the server stop, then the tick log closes."""
        try:
            self.state.halt(emergency=False)
            self.controller.tick()
        finally:
            try:
                self.knee.stop()
                self.server.close()
            finally:
                if self.controller.tick_log is not None:
                    self.controller.tick_log.close()
