"""The everyday set (capability everyday_set, osl_agent.everyday): stored through the
protocol in a file, kept across a power cycle (a new agent process on the same file walks on
it from power-up), refused outside the declared bounds; an agent without a file does not
announce the capability and answers the messages as an unknown type."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from osl_agent.agent import Agent
from osl_agent.config import load_config
from osl_agent.knee import GaitRecording, ReplayKnee
from osl_agent.params import Params
from tests.client import KEY, RawClient
from tests.conftest import drive


def _agent(gait: GaitRecording, tmp_path: Path, everyday: Path | None) -> Agent:
    cfg = load_config(None, body_weight_n=gait.body_weight_n)
    knee = ReplayKnee(cfg.hardware, cfg.rate_hz, gait, ambient_c=21.0)
    return Agent(cfg, knee, KEY, port=0, audit_path=tmp_path / "audit.jsonl",
                 everyday_path=everyday).start()  # fmt: skip


def _everyday_set(a: Agent) -> dict[str, Any]:
    """The safe set with STF K halfway to its upper bound (inside the declared bounds)."""
    safe, hi = a.cfg.safe(), a.cfg.declared_bounds().upper
    rows = [list(r) for r in safe.rows]
    rows[0][0] = (safe.rows[0][0] + hi.rows[0][0]) / 2
    return Params(rows=tuple(tuple(r) for r in rows)).to_wire()  # type: ignore[arg-type]


def test_the_everyday_set_is_stored_and_walked_after_a_power_cycle(
    gait: GaitRecording, tmp_path: Path
) -> None:
    path = tmp_path / "everyday.json"
    a = _agent(gait, tmp_path, path)
    mine = _everyday_set(a)
    try:

        def store() -> dict[str, Any]:
            c = RawClient(a.server.address)
            c.send("everyday_get")
            empty = c.recv_type("everyday")
            bad = json.loads(json.dumps(mine))
            bad["STF"]["k_nm_per_deg"] = 1e3
            c.send("everyday_store", params=bad)
            refused = c.recv_type("everyday")
            c.send("everyday_store", params=mine)
            stored = c.recv_type("everyday")
            c.close()
            return {"welcome": c.welcome, "empty": empty, "refused": refused, "stored": stored}

        got = drive(a, store)
    finally:
        a.close()
    assert "everyday_set" in got["welcome"]["capabilities"]
    assert got["welcome"]["everyday_params"] is None and got["empty"]["params"] is None
    assert got["refused"]["accepted"] is False and got["refused"]["code"] == "OUT_OF_BOUNDS"
    assert "STF.k_nm_per_deg" in got["refused"]["detail"]
    assert got["stored"]["accepted"] is True and got["stored"]["params"] == mine
    assert json.loads(path.read_text())["params"] == mine

    b = _agent(gait, tmp_path, path)  # power cycle: a new process on the same file
    try:

        def after() -> dict[str, Any]:
            c = RawClient(b.server.address)
            c.send("get_status")
            status = c.recv_type("status")
            c.send("stop", emergency=False, reason="end")
            c.recv_type("stop_ack")
            c.send("get_status")
            stopped = c.recv_type("status")
            c.close()
            return {"welcome": c.welcome, "status": status, "stopped": stopped}

        got = drive(b, after)
    finally:
        b.close()
    assert got["welcome"]["params"] == mine and got["welcome"]["everyday_params"] == mine
    assert got["welcome"]["applied_seq"] == 0  # the device's own set
    assert got["status"]["params"] == mine
    assert got["stopped"]["params"] == b.cfg.safe().to_wire()  # a stop still means safe


def test_an_agent_without_an_everyday_file_has_no_such_capability(
    gait: GaitRecording, tmp_path: Path
) -> None:
    a = _agent(gait, tmp_path, None)
    try:

        def script() -> dict[str, Any]:
            c = RawClient(a.server.address)
            c.send("everyday_get")
            err = c.recv_type("error")
            c.close()
            return {"welcome": c.welcome, "err": err}

        got = drive(a, script)
    finally:
        a.close()
    assert "everyday_set" not in got["welcome"]["capabilities"]
    assert "everyday_params" not in got["welcome"]
    assert got["err"]["code"] == "UNKNOWN_TYPE" and "everyday_set" in got["err"]["detail"]
    assert got["welcome"]["params"] == a.cfg.safe().to_wire()
