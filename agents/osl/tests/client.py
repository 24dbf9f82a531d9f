"""A minimal protocol client for the agent's tests (kneetune's client is tested end to end
in kneetune's own suite, tests/agents/test_osl_agent.py)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from websockets.sync.client import ClientConnection, connect

from osl_agent import wire as w

KEY = "agent-test-key"


class RawClient:
    """One authenticated connection; send() stamps counters, recv_type() waits by type."""

    def __init__(
        self, address: str, key: str = KEY, boot_id: str = "", resume_from: int = 0
    ) -> None:
        self.ws: ClientConnection = connect(address, subprotocols=[w.SUBPROTOCOL], proxy=None)  # type: ignore[list-item]
        nonce = w.new_nonce()
        pk = key.encode()
        hello = {"versions": [1], "client_id": "agent-test", "client_nonce": nonce.hex(),
                 "boot_id": boot_id, "resume_from": resume_from}  # fmt: skip
        self.ws.send(w.Sender(pk).frame("hello", hello))
        self.welcome = w.unseal(pk, self.ws.recv(timeout=5))  # type: ignore[arg-type]
        assert self.welcome["type"] == "welcome", self.welcome
        assert self.welcome["client_nonce"] == nonce.hex()
        self.key = w.derive_session_key(pk, nonce, bytes.fromhex(self.welcome["device_nonce"]))
        self.tx = w.Sender(self.key)
        self.got: list[dict[str, Any]] = []
        self._last_tx = time.monotonic()

    def send(self, type_: str, **fields: Any) -> int:
        self.ws.send(self.tx.frame(type_, fields))
        self._last_tx = time.monotonic()
        return self.tx.n

    def walk_under(self, seq: int, params: dict[str, Any]) -> dict[str, Any]:
        """Send a set, check it is accepted, return the first whole cycle walked under it."""
        self.send("param_set", seq=seq, params=params)
        ack = self.recv_type("param_ack")
        assert ack["accepted"] is True and ack["seq"] == seq, ack
        return self.recv_type("cycle", 10, pred=lambda m: m["param_seq"] == seq)

    def send_raw(self, frame: bytes) -> None:
        self.ws.send(frame)

    def recv_type(
        self,
        type_: str,
        timeout_s: float = 5.0,
        pred: Callable[[dict[str, Any]], bool] | None = None,
    ) -> dict[str, Any]:
        """The next message of `type_` (and pred); heartbeats go out while waiting."""
        deadline = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            left = deadline - now
            if left <= 0:
                seen = [m["type"] for m in self.got[-10:]]
                raise TimeoutError(f"no {type_} within {timeout_s} s; got {seen}")
            if now - self._last_tx >= w.HEARTBEAT_INTERVAL_S:
                self.send("heartbeat", t_ms=int(now * 1000))
            try:
                frame = self.ws.recv(timeout=min(left, w.HEARTBEAT_INTERVAL_S))
            except TimeoutError:
                continue
            msg = w.unseal(self.key, frame)  # type: ignore[arg-type]
            self.got.append(msg)
            if msg["type"] == type_ and (pred is None or pred(msg)):
                return msg

    def close(self) -> None:
        self.ws.close()


class Background:
    """Run a client script in a thread while the test's main thread runs the control loop."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.result: Any = None
        self.error: BaseException | None = None
        self._fn = fn
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        try:
            self.result = self._fn()
        except BaseException as e:  # re-raised in the test's thread by value()
            self.error = e

    def value(self) -> Any:
        self.thread.join(timeout=10)
        if self.error is not None:
            raise self.error
        return self.result
