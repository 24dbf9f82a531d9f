"""The device side of protocol v1 against a raw client: handshake, tags, counters, bounds
refusal, retries, the emergency-stop latch, parameter sets at heel strike, resend."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from osl_agent import wire as w
from osl_agent.agent import Agent
from osl_agent.params import Params
from tests.client import KEY, RawClient
from tests.conftest import drive

Make = Callable[..., Agent]


def _set(safe: Params, phase: int, col: int, value: float) -> dict[str, Any]:
    rows = [list(r) for r in safe.rows]
    rows[phase][col] = value
    return Params(rows=tuple(tuple(r) for r in rows)).to_wire()  # type: ignore[arg-type]


def test_welcome_declares_bounds_safe_set_and_timing(make_agent: Make) -> None:
    a = make_agent()

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        hb = c.recv_type("heartbeat", 2)
        c.close()
        return {"welcome": c.welcome, "hb": hb}

    got = drive(a, script)
    wel, hb = got["welcome"], got["hb"]
    assert wel["n"] == 1 and wel["version"] == 1 and wel["state"] == "walking"
    assert wel["bounds"] == a.cfg.declared_bounds().to_wire()
    assert wel["safe_params"] == a.cfg.safe_params == wel["params"]
    assert wel["sample_rate_hz"] == 200.0 and wel["heartbeat_interval_ms"] == 200
    assert wel["units"]["k_nm_per_deg"] == "Nm/deg" and "estop_latch" in wel["capabilities"]
    assert hb["n"] >= 2 and {"state", "applied_seq", "next_cycle", "latched"} <= set(hb)


def test_wrong_pairing_key_is_refused_with_4401(make_agent: Make) -> None:
    a = make_agent()

    def script() -> tuple[int | None, dict[str, Any]]:
        ws = connect(a.server.address, subprotocols=[w.SUBPROTOCOL], proxy=None)  # type: ignore[list-item]
        hello = {"versions": [1], "client_id": "x", "client_nonce": "00" * 16, "boot_id": "",
                 "resume_from": 0}  # fmt: skip
        ws.send(w.Sender(b"not-the-key").frame("hello", hello))
        err = w.unseal(KEY.encode(), ws.recv(timeout=5))  # type: ignore[arg-type]
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=5)
        return ws.close_code, err

    code, err = drive(a, script)
    assert code == w.CLOSE_AUTH_FAILED and err["code"] == "AUTH_FAILED"


def test_bad_frames_get_errors_and_the_link_stays(make_agent: Make) -> None:
    a = make_agent()

    def script() -> list[str]:
        c = RawClient(a.server.address)
        codes = []
        frame = c.tx.frame("get_status", {})
        c.send_raw(frame[:-1] + bytes([frame[-1] ^ 1]))  # corrupt: BAD_TAG
        codes.append(c.recv_type("error")["code"])
        c.send_raw(frame)  # the intact frame: accepted
        c.recv_type("status")
        c.send_raw(frame)  # the same n again: DUPLICATE
        codes.append(c.recv_type("error")["code"])
        c.send("param_set", seq=1, params={"STF": {}})  # BAD_FIELD
        codes.append(c.recv_type("error")["code"])
        c.send("cycle", index=0)  # a device-bound type only: UNKNOWN_TYPE
        codes.append(c.recv_type("error")["code"])
        c.recv_type("heartbeat")  # still linked
        c.close()
        return codes

    assert drive(a, script) == ["BAD_TAG", "DUPLICATE", "BAD_FIELD", "UNKNOWN_TYPE"]


def test_out_of_bounds_is_refused_and_nothing_applied(make_agent: Make, tmp_path: Path) -> None:
    a = make_agent()
    safe = a.cfg.safe()

    def script() -> list[dict[str, Any]]:
        c = RawClient(a.server.address)
        acks = []
        c.send("param_set", seq=1, params=_set(safe, 2, 0, 5.0))  # SWF K 5 > 1.2
        acks.append(c.recv_type("param_ack"))
        c.send("param_set", seq=2, params=_set(safe, 0, 1, -3.0))  # STF theta_e < 0
        acks.append(c.recv_type("param_ack"))
        acks.append(c.recv_type("status") if c.send("get_status") else {})
        c.close()
        return acks

    bad_k, bad_th, status = drive(a, script)
    assert bad_k["accepted"] is False and bad_k["code"] == "OUT_OF_BOUNDS"
    assert "SWF.k_nm_per_deg=5 outside [0.1, 1.2]" in bad_k["detail"]
    assert bad_th["code"] == "OUT_OF_BOUNDS" and "STF.theta_e_deg=-3" in bad_th["detail"]
    assert status["applied_seq"] == 0 and status["params"] == a.cfg.safe_params
    assert a.controller.active == safe and a.controller.active_seq == 0
    audit = [json.loads(ln) for ln in (tmp_path / "audit.jsonl").read_text().splitlines()]
    assert [e["code"] for e in audit if e["event"] == "param_set"] == ["OUT_OF_BOUNDS"] * 2


def test_sets_apply_at_heel_strike_retries_and_stale(make_agent: Make) -> None:
    a = make_agent()
    new = _set(a.cfg.safe(), 1, 1, 12.0)  # STE theta_e 12 deg

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        c.send("param_set", seq=5, params=new)
        ack = c.recv_type("param_ack")
        c.send("param_set", seq=5, params=new)  # a retry: the same answer, duplicate
        dup = c.recv_type("param_ack")
        c.send("param_set", seq=4, params=new)
        stale = c.recv_type("param_ack")
        cyc = c.recv_type("cycle", 10, pred=lambda m: m["param_seq"] == 5)
        c.close()
        return {"ack": ack, "dup": dup, "stale": stale, "cycle": cyc}

    got = drive(a, script)
    assert got["ack"] == {**got["ack"], "accepted": True, "applied_seq": 5, "seq": 5}
    assert got["dup"]["accepted"] is True and got["dup"]["duplicate"] is True
    assert got["stale"]["code"] == "STALE_SEQ"
    cyc = got["cycle"]
    assert cyc["phase"][0] == 0 and cyc["flags"] == []  # a whole cycle, heel strike to heel strike
    assert set(cyc["phase"]) == {0, 1, 2, 3}
    assert cyc["t_s"][1] - cyc["t_s"][0] == pytest.approx(0.005)
    # the control loop switched to set 5 at a heel strike (STF), not when it was acknowledged
    assert (5, 0, "heel_strike") in a.controller.switches
    assert [s for s in a.controller.switches if s[0] == 5] == [(5, 0, "heel_strike")]


def test_emergency_stop_latches_until_reset_to_safe(make_agent: Make) -> None:
    a = make_agent()
    new = _set(a.cfg.safe(), 0, 0, 2.5)

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        c.walk_under(1, new)
        n = c.send("stop", emergency=True, reason="test estop")
        ack = c.recv_type("stop_ack")
        c.send("param_set", seq=2, params=new)
        refused = c.recv_type("param_ack")
        c.close()
        again = RawClient(a.server.address)  # a new connection does not release the latch
        c2 = {"welcome": again.welcome}
        again.send("stop", emergency=False, reason="end")  # a plain stop keeps it latched too
        c2["stop"] = again.recv_type("stop_ack")
        again.send("param_set", seq=3, params=new)
        c2["refused"] = again.recv_type("param_ack")
        again.send("reset_to_safe", seq=4)
        c2["reset"] = again.recv_type("param_ack")
        c2["cycle"] = again.recv_type("cycle", 10, pred=lambda m: m["param_seq"] == 4)
        again.close()
        return {"n": n, "ack": ack, "refused": refused, **c2}

    got = drive(a, script)
    assert got["ack"] == {**got["ack"], "ref_n": got["n"], "emergency": True, "latched": True,
                          "state": "estopped"}  # fmt: skip
    assert got["refused"]["code"] == "ESTOPPED"
    assert got["welcome"]["state"] == "estopped" and got["welcome"]["latched"] is True
    assert got["stop"]["latched"] is True and got["stop"]["state"] == "estopped"
    assert got["refused"]["code"] == "ESTOPPED"
    assert got["reset"]["accepted"] is True and got["reset"]["applied_seq"] == 4
    assert not a.state.latched and a.state.state == "walking"
    assert a.controller.active == a.cfg.safe()


def test_resend_and_replay_after_reconnection(make_agent: Make) -> None:
    a = make_agent()

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        first = c.recv_type("cycle", 10)
        second = c.recv_type("cycle", 10)
        c.send("resend", from_cycle=first["index"], to_cycle=second["index"] + 1)
        r1, r2 = c.recv_type("cycle"), c.recv_type("cycle")
        c.close()
        again = RawClient(
            a.server.address, boot_id=c.welcome["boot_id"], resume_from=first["index"]
        )
        replay = again.recv_type("cycle")
        again.close()
        return {"first": first, "second": second, "resent": [r1, r2], "replay": replay}

    got = drive(a, script)
    assert [m["index"] for m in got["resent"]] == [got["first"]["index"], got["second"]["index"]]
    assert got["resent"][0]["t_s"] == got["first"]["t_s"]
    assert got["replay"]["index"] == got["first"]["index"]
