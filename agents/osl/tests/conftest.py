"""Fixtures: an agent on the SDK's offline actuator replaying the recorded gait."""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from opensourceleg.logging.logger import Logger, LogLevel

from osl_agent.agent import Agent
from osl_agent.config import AgentConfig, load_config
from osl_agent.knee import DEFAULT_GAIT, GaitRecording, ReplayKnee
from tests.client import KEY, Background

# the SDK's logger writes files to the working directory unless told otherwise
# (INFO, as the agent's cli sets it: the SDK's DEBUG default writes a line on every tick)
Logger(log_path=str(Path(tempfile.gettempdir()) / "osl-agent-tests"), file_name="opensourceleg",
       file_level=LogLevel.INFO, enable_csv_logging=False)  # fmt: skip

SPEED = 4.0
"""Replay speed in the tests (x real time): the loop ticks at 800 Hz, samples stay 200 Hz."""


@pytest.fixture(scope="session")
def gait() -> GaitRecording:
    return GaitRecording.load(DEFAULT_GAIT)


def build_agent(
    gait: GaitRecording, tmp_path: Path, ambient_c: float = 21.0, **overrides: Any
) -> Agent:
    cfg: AgentConfig = load_config(None, body_weight_n=gait.body_weight_n, **overrides)
    knee = ReplayKnee(cfg.hardware, cfg.rate_hz, gait, ambient_c=ambient_c)
    return Agent(cfg, knee, KEY, port=0, audit_path=tmp_path / "audit.jsonl").start()


@pytest.fixture
def make_agent(gait: GaitRecording, tmp_path: Path) -> Iterator[Callable[..., Agent]]:
    made: list[Agent] = []

    def make(**overrides: Any) -> Agent:
        a = build_agent(gait, tmp_path, **overrides)
        made.append(a)
        return a

    yield make
    for a in made:
        a.close()


def drive(agent: Agent, script: Callable[[], Any], max_sample_s: float = 60.0) -> Any:
    """Run `script` (a client) in a thread while the control loop runs here, in the main
    thread, until the script returns; max_sample_s of sample time is the deadline."""
    bg = Background(script)
    bg.thread.start()
    agent.run(speed=SPEED, max_ticks=int(max_sample_s * agent.cfg.rate_hz),
              should_stop=lambda: not bg.thread.is_alive())  # fmt: skip
    return bg.value()
