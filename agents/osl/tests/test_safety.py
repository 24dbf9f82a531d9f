"""The agent's own safety: joint, current and thermal limits are protocol faults; the torque
limit clamps the equilibrium angle and flags the cycle. Limits are set low (config) so the
replayed gait crosses them; the thermal case heats the SDK's thermal model in a hot room."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from osl_agent.agent import Agent
from osl_agent.config import SafetyConfig
from osl_agent.units import angle_rad
from tests.client import RawClient
from tests.conftest import drive
from tests.test_protocol import _set

Make = Callable[..., Agent]


def _until_fault(a: Agent, code: str, then_reset: bool = False) -> dict[str, Any]:
    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        fault = c.recv_type("fault", 10, pred=lambda m: m["code"] == code)
        out = {"fault": fault, "status": (c.send("get_status"), c.recv_type("status"))[1]}
        if then_reset:
            c.send("reset_to_safe", seq=1)
            out["reset"] = c.recv_type("param_ack")
        c.close()
        return out

    return drive(a, script)


def test_joint_limit_is_a_fatal_fault_and_holds(make_agent: Make) -> None:
    a = make_agent(safety=SafetyConfig(knee_max_deg=50.0))  # the swing peak is ~68 deg
    got = _until_fault(a, "JOINT_LIMIT", then_reset=True)
    assert got["fault"]["fatal"] is True and "outside [-5, 50]" in got["fault"]["detail"]
    assert got["status"]["state"] == "stopped" and got["status"]["applied_seq"] == 0
    assert a.controller.active == a.cfg.safe()
    # reset_to_safe is refused while the knee is beyond the limit, or accepted once it is
    # back inside and walking resumes (both are correct; which one depends on the phase)
    r = got["reset"]
    assert (r["accepted"] is False and "JOINT_LIMIT" in r["detail"]) or r["accepted"] is True


def test_current_limit_is_a_fatal_fault(make_agent: Make) -> None:
    # offline, the motor current follows the commanded torque (about 8 A in swing)
    a = make_agent(safety=SafetyConfig(max_current_ma=2000.0, current_limit_ms=20.0))
    got = _until_fault(a, "CURRENT_LIMIT")
    assert got["fault"]["fatal"] is True and "above 2000 mA for 20 ms" in got["fault"]["detail"]
    assert got["status"]["state"] == "stopped"


def test_overtemperature_warns_then_stops(make_agent: Make) -> None:
    # a 60 C room and limits just above it: the SDK's thermal model, fed the swing current,
    # crosses the warning and then the maximum within seconds of walking
    a = make_agent(ambient_c=60.0, safety=SafetyConfig(winding_warn_c=61.0, winding_max_c=61.5))

    def script() -> list[dict[str, Any]]:
        c = RawClient(a.server.address)
        warn = c.recv_type("fault", 20, pred=lambda m: m["code"] == "OVERTEMP")
        fatal = c.recv_type("fault", 20, pred=lambda m: m["code"] == "OVERTEMP")
        c.close()
        # a client that links later learns why the knee is stopped (the fault is held: the
        # winding stays above the warning while the knee holds its safe set)
        later = RawClient(a.server.address)
        held = later.recv_type("fault", 2)
        later.close()
        return [warn, fatal, held]

    warn, fatal, held = drive(a, script)
    assert held == {**held, "code": "OVERTEMP", "fatal": True, "detail": fatal["detail"]}
    assert warn["fatal"] is False and "above 61 C" in warn["detail"]
    assert fatal["fatal"] is True and "above 61.5 C" in fatal["detail"]
    assert a.state.state == "stopped" and a.state.fault_hold == "OVERTEMP"


def test_torque_limit_clamps_and_flags_the_cycle(make_agent: Make) -> None:
    a = make_agent(safety=SafetyConfig(max_torque_nm=5.0))
    stiff = _set(a.cfg.safe(), 2, 0, 1.2)  # SWF K 1.2 Nm/deg: far above 5 Nm in swing

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        c.send("param_set", seq=1, params=stiff)
        c.recv_type("param_ack")
        fault = c.recv_type("fault", 10, pred=lambda m: m["code"] == "TORQUE_LIMIT")
        cyc = c.recv_type("cycle", 10, pred=lambda m: m["param_seq"] == 1)
        c.close()
        return {"fault": fault, "cycle": cyc}

    got = drive(a, script)
    assert got["fault"]["fatal"] is False
    assert "fault" in got["cycle"]["flags"]
    # what the actuator was last commanded stays within the limit
    knee = a.knee
    assert abs(knee.last_torque_nm) <= 5.0 + 1e-9  # type: ignore[attr-defined]
    assert a.controller.active.sdk(2).k_nm_per_rad * angle_rad(1.0) == pytest.approx(1.2)


def test_a_failing_tick_is_a_fatal_internal_fault(make_agent: Make) -> None:
    a = make_agent()
    real_read, calls = a.knee.read, {"n": 0}

    def read_failing_once():  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 50:  # one bad sensor read, as a driver error would raise it
            raise RuntimeError("sensor bus error")
        return real_read()

    a.knee.read = read_failing_once  # type: ignore[method-assign]
    got = _until_fault(a, "INTERNAL")
    assert got["fault"]["fatal"] is True and "sensor bus error" in got["fault"]["detail"]
    assert got["status"]["state"] == "stopped" and got["status"]["applied_seq"] == 0
    assert a.controller.tick_index > 50  # the loop went on
