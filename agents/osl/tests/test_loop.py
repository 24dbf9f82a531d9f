"""The control loop is independent of the network: a lost link never stalls a tick, the knee
keeps walking under the last applied set, cycles walked meanwhile are replayed on reconnection.
Tick timing is measured and printed (pytest -s), not asserted: it depends on the machine."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest
from websockets.exceptions import ConnectionClosed

from osl_agent.agent import Agent
from osl_agent.controller import format_stats
from tests.client import RawClient
from tests.conftest import SPEED, drive
from tests.test_protocol import _set

Make = Callable[..., Agent]


def test_link_loss_does_not_stall_the_loop(make_agent: Make) -> None:
    a = make_agent()
    new = _set(a.cfg.safe(), 3, 1, 9.0)

    def script() -> dict[str, Any]:
        c = RawClient(a.server.address)
        last = c.walk_under(1, new)
        # silence: nothing sent, nothing read, the socket left open (a pulled cable)
        t0, ticks0, cycles0 = time.monotonic(), a.controller.tick_index, a.state.next_cycle
        time.sleep(1.5)
        lost = a.server.stats.link_losses
        ticks1, cycles1 = a.controller.tick_index, a.state.next_cycle
        silent_s = time.monotonic() - t0
        with pytest.raises((ConnectionClosed, TimeoutError, OSError)):
            while True:  # the agent aborted the connection: whatever was queued, then closed
                c.ws.recv(timeout=2)
        again = RawClient(
            a.server.address, boot_id=c.welcome["boot_id"], resume_from=last["index"] + 1
        )
        replayed = again.recv_type("cycle", 5)
        status = (again.send("get_status"), again.recv_type("status"))[1]
        again.close()
        return {
            "lost": lost, "ticks": ticks1 - ticks0, "cycles": cycles1 - cycles0,
            "silent_s": silent_s, "last": last, "replayed": replayed, "status": status,
        }  # fmt: skip

    got = drive(a, script)
    stats = a.controller.stats.summary(a.cfg.rate_hz * SPEED)
    print(f"\ncontrol loop (x{SPEED:g} replay, link lost for {got['silent_s']:.2f} s wall):")
    print("  ", format_stats(stats))
    nominal = got["silent_s"] * a.cfg.rate_hz * SPEED
    print(f"   ticks during the silence: {got['ticks']} (nominal {nominal:.0f}); "
          f"cycles walked: {got['cycles']}")  # fmt: skip
    assert got["lost"] == 1  # the agent declared the link lost (no valid frame for 1 s)...
    assert got["cycles"] >= 2  # ...and kept walking and recording: ticks went on meanwhile
    assert got["status"]["state"] == "walking" and got["status"]["applied_seq"] == 1
    assert a.controller.active_seq == 1  # still the last applied set, not the safe set
    r = got["replayed"]  # walked while unlinked, buffered, replayed from resume_from
    assert r["index"] == got["last"]["index"] + 1 and r["param_seq"] == 1


def test_loop_rate_is_printed(make_agent: Make) -> None:
    """Real time (x1) for 2 s of sample time with a linked client: timing printed."""
    a = make_agent()

    def script() -> int:
        c = RawClient(a.server.address)
        got = 0
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            c.send("heartbeat", t_ms=int(time.monotonic() * 1000))  # the client's side of it
            try:
                c.recv_type("cycle", 0.2)
                got += 1
            except TimeoutError:
                pass
        c.close()
        return got

    from tests.client import Background

    bg = Background(script)
    bg.thread.start()
    a.run(speed=1.0, max_ticks=int(2.0 * a.cfg.rate_hz))
    cycles = bg.value()
    print(f"\ncontrol loop at x1 with a client streaming {cycles} cycles:")
    print("  ", format_stats(a.controller.stats.summary(a.cfg.rate_hz)))
    assert a.controller.tick_index >= int(2.0 * a.cfg.rate_hz)


def test_phase_locked_loop_reanchors_after_a_long_stall() -> None:
    """A tick that stalls 40 periods moves the deadline grid instead of bursting 40 ticks."""
    from osl_agent.rtloop import PhaseLockedLoop

    loop = PhaseLockedLoop(dt=0.005, max_behind=10)
    n = 0
    for _t in loop:
        n += 1
        if n == 3:
            time.sleep(0.2)  # the stall under test (40 periods)
        if n >= 6:
            loop.stop()
    assert loop.skipped >= 30 and n == 6
