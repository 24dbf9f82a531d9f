"""A latched stop holds still: while e-stopped, after a fatal fault and through a dropped link,
the knee gets one fixed, phase-independent set (hold_params), not the phase of the moment,
until the clinician's release (reset_to_safe). Checked in the tick log."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from osl_agent.agent import Agent
from osl_agent.config import SafetyConfig, load_config
from osl_agent.knee import GaitRecording, ReplayKnee
from osl_agent.wire import PHASES
from tests.client import KEY, RawClient
from tests.conftest import SPEED, drive
from tests.postures import posture, read_log, write_gait
from tests.test_protocol import _set

HOLD = (1.73, 5.0, 0.055)


@pytest.fixture
def agents(tmp_path: Path) -> Iterator[list[Agent]]:
    made: list[Agent] = []
    yield made
    for a in made:
        a.close()


def _agent(made: list[Agent], gait: GaitRecording, tmp_path: Path, **overrides: Any) -> Agent:
    cfg = load_config(None, body_weight_n=gait.body_weight_n, **overrides)
    knee = ReplayKnee(cfg.hardware, cfg.rate_hz, gait)
    a = Agent(cfg, knee, KEY, port=0, audit_path=tmp_path / "audit.jsonl",
              tick_log=tmp_path / "ticks.csv").start()  # fmt: skip
    made.append(a)
    return a


def _sample_time(a: Agent, c: RawClient, seconds: float) -> None:
    """Keep the link alive (heartbeats) while `seconds` of sample time pass."""
    end = a.controller.tick_index + int(seconds * a.cfg.rate_hz)
    deadline = time.monotonic() + 10 * seconds / SPEED + 5
    while a.controller.tick_index < end:
        assert time.monotonic() < deadline, "the control loop stalled"
        c.recv_type("heartbeat", 2)


def _estop_script(a: Agent, walk_first: bool) -> dict[str, Any]:
    c = RawClient(a.server.address)
    if walk_first:
        c.walk_under(1, _set(a.cfg.safe(), 2, 1, 50.0))
    else:
        _sample_time(a, c, 1.0)
    c.send("stop", emergency=True, reason="test")
    ack = c.recv_type("stop_ack")
    _sample_time(a, c, 3.0)
    # the link drops (silence; the agent aborts after 1 s), then the clinician reconnects
    silent_from = time.monotonic()
    while a.server.stats.link_losses == 0:
        assert time.monotonic() - silent_from < 5, "link loss not declared"
        time.sleep(0.05)
    again = RawClient(a.server.address)
    _sample_time(a, again, 2.0)
    welcome = again.welcome
    again.send("reset_to_safe", seq=2)
    release = again.recv_type("param_ack")
    _sample_time(a, again, 3.0)
    again.close()
    return {"ack": ack, "welcome": welcome, "release": release}


@pytest.mark.parametrize("what", ["walking", "standing"])
def test_estop_holds_one_set_through_a_dropped_link(
    agents: list[Agent], tmp_path: Path, gait: GaitRecording, what: str
) -> None:
    if what == "standing":
        ang, load = posture(2.0, 3.0, gait.body_weight_n)
        gait = write_gait(tmp_path / "stand.csv", ang, load, gait.body_weight_n)
    # a torque limit above the hold set's largest torque on the replay (1.73 x 63 deg):
    # the commanded set is then exactly the hold set, never clamped
    a = _agent(agents, gait, tmp_path, safety=SafetyConfig(max_torque_nm=150.0))
    got = drive(a, lambda: _estop_script(a, walk_first=what == "walking"))
    assert got["ack"]["latched"] is True
    assert got["welcome"]["latched"] is True and got["welcome"]["state"] == "estopped"
    assert got["release"]["accepted"] is True
    a.controller.tick_log.close()  # type: ignore[union-attr]
    rows = read_log(tmp_path / "ticks.csv")
    latched = [r for r in rows if r["latched"] == 1]
    assert len(latched) >= 6 * 200  # 3 s linked, >= 1 s silent, 2 s after the reconnection
    assert {r["phase"] for r in latched} == {"HOLD"}
    sets = {(r["cmd_k_nm_per_deg"], r["cmd_theta_e_deg"], r["cmd_c_nms_per_deg"]) for r in latched}
    assert sets == {HOLD}
    first = rows.index(latched[0])
    after = [r["phase"] for r in rows[rows.index(latched[-1]) + 1 :]]
    assert set(after) <= {*PHASES, "SIT"} and "STE" in after  # released: the FSM's phases again
    if what == "standing":
        assert {r["phase"] for r in rows[:first]} <= {"SIT", "STF", "STE"}
        assert max(abs(r["cmd_torque_nm"]) for r in rows) <= 20.0
        assert set(after) <= {"STF", "STE"}
    else:  # the FSM kept detecting the gait under the hold set (so walking can resume)
        knee = np.array([r["knee_deg"] for r in latched])
        assert knee.max() > 60.0 and knee.min() < 10.0


def test_a_fatal_fault_holds_until_released(
    agents: list[Agent], tmp_path: Path, gait: GaitRecording
) -> None:
    a = _agent(agents, gait, tmp_path, safety=SafetyConfig(knee_max_deg=50.0, max_torque_nm=150.0))

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        fault = c.recv_type("fault", 10, pred=lambda m: m["code"] == "JOINT_LIMIT")
        _sample_time(a, c, 3.0)  # the condition clears and returns every swing: still held
        c.close()
        later = RawClient(a.server.address)  # a new connection does not release it
        state = later.welcome["state"]
        _sample_time(a, later, 1.0)
        later.close()
        return {"fault": fault, "state": state}

    got = drive(a, script)
    assert got["fault"]["fatal"] is True and got["state"] == "stopped"
    a.controller.tick_log.close()  # type: ignore[union-attr]
    rows = read_log(tmp_path / "ticks.csv")
    over = next(i for i, r in enumerate(rows) if r["knee_deg"] > 50.0)
    held = rows[over + 1 :]
    assert len(held) >= 4 * 200 and {r["phase"] for r in held} == {"HOLD"}
    assert {(r["cmd_k_nm_per_deg"], r["cmd_theta_e_deg"]) for r in held} == {HOLD[:2]}
