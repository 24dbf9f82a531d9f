"""The device side of the protocol: a WebSocket server on its own asyncio thread.

Handshake (pairing key, nonces, session key), frame tags and counters, heartbeats both ways,
parameter sets checked against the agent's declared bounds, stop and the latched emergency
stop, cycle streaming with a 256-cycle ring buffer and `resend`. Acknowledgments and stops
jump the outbound queue. On link loss (no valid frame for 1 s) the connection is aborted and
the knee keeps walking under the last applied set; cycles keep being buffered for the next
hello. Spec: docs/device-protocol.md. The control loop never calls into this thread except
through `post_cycle` / `post_fault`, which only schedule work on its event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from osl_agent import wire as w
from osl_agent.everyday import TYPES as EVERYDAY_TYPES
from osl_agent.everyday import Everyday, reply, welcome_fields
from osl_agent.params import Bounds, Params
from osl_agent.state import DeviceState

log = logging.getLogger(__name__)

FIRMWARE = "osl-agent-1.0 (opensourceleg 3.5.0)"


class Audit:
    """Append-only JSON lines of what the agent received and did (for the lab and tests)."""

    def __init__(self, path: str | Path | None) -> None:
        self._f = None if path is None else open(path, "a", encoding="utf-8")
        self._lock = threading.Lock()

    def write(self, event: str, **fields: Any) -> None:
        if self._f is None:
            return
        line = json.dumps({"t": round(time.time(), 6), "event": event, **fields})
        with self._lock:
            self._f.write(line + "\n")
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


class _Conn:
    def __init__(self, ws: ServerConnection, key: bytes) -> None:
        self.ws, self.key = ws, key
        self.sender = w.Sender(key)
        self.counter = w.FrameCounter()
        self.last_rx = time.monotonic()
        self.queue: asyncio.PriorityQueue[tuple[int, int, str, dict[str, Any]]] = (
            asyncio.PriorityQueue()
        )
        self.order = 0

    def post(self, type_: str, fields: dict[str, Any], urgent: bool = False) -> None:
        self.order += 1
        self.queue.put_nowait((0 if urgent else 1, self.order, type_, fields))

    async def run_outbox(self) -> None:
        while True:  # the counter is stamped when a frame leaves, so n always increases
            _, _, type_, fields = await self.queue.get()
            await self.ws.send(self.sender.frame(type_, fields))


@dataclass
class ServerStats:
    connections: int = 0
    link_losses: int = 0
    rejected: list[tuple[str, str]] = field(default_factory=list)


class AgentServer:
    """Serve `state` on ws://host:port (port 0: a free one); start() returns once listening."""

    def __init__(
        self,
        state: DeviceState,
        bounds: Bounds,
        pairing_key: str,
        device_id: str,
        sample_rate_hz: float,
        host: str = "127.0.0.1",
        port: int = 8765,
        audit: Audit | None = None,
        everyday: Everyday | None = None,
    ) -> None:
        self.state, self.bounds = state, bounds
        self.everyday = everyday  # capability everyday_set (osl_agent.everyday)
        self._key = w.pairing_key_bytes(pairing_key)
        self.device_id, self.sample_rate_hz = device_id, sample_rate_hz
        self.host, self.port = host, port
        self.audit = audit or Audit(None)
        self.boot_id = uuid.uuid4().hex
        self.stats = ServerStats()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="osl-agent-net", daemon=True
        )
        self._server: Server | None = None
        self._active: _Conn | None = None
        self._last_ack: dict[str, Any] | None = None
        self._tasks: set[asyncio.Task[Any]] = set()

    @property
    def address(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> AgentServer:
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._listen(), self._loop).result(timeout=10)
        return self

    def close(self) -> None:
        if self._loop.is_closed():
            return
        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop).result(timeout=5)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5)
        self._loop.close()
        self.audit.close()

    # ---- called from the control loop (must never block) ----------------------------------
    def post_cycle(self, msg: dict[str, Any]) -> None:
        self._call(self._post_active, "cycle", msg, False)

    def post_fault(self, code: str, detail: str, fatal: bool) -> None:
        self._call(self._fault, {"code": code, "detail": detail, "fatal": fatal})

    def _call(self, *args: Any) -> None:
        with contextlib.suppress(RuntimeError):  # loop closed during shutdown
            self._loop.call_soon_threadsafe(*args)

    def _fault(self, fields: dict[str, Any]) -> None:
        self.audit.write("fault", **fields)  # file I/O here, on the network thread
        self._post_active("fault", fields, True)

    def _post_active(self, type_: str, fields: dict[str, Any], urgent: bool) -> None:
        if self._active is not None:
            self._active.post(type_, fields, urgent)

    # ---- server ---------------------------------------------------------------------------
    async def _listen(self) -> None:
        self._server = await serve(
            self._handle, self.host, self.port, subprotocols=[w.SUBPROTOCOL],  # type: ignore[list-item]
            compression=None, ping_interval=None, max_size=w.MAX_FRAME_BYTES, close_timeout=0.5,
        )  # fmt: skip
        self.port = self._server.sockets[0].getsockname()[1]

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close(close_connections=False)
            for ws in list(self._server.connections):
                ws.transport.abort()
            await self._server.wait_closed()

    async def _refuse_hello(
        self, ws: ServerConnection, code: w.ErrorCode, detail: str, ref_n: int
    ) -> None:
        self.stats.rejected.append((code.value, detail))
        log.warning("hello refused: %s %s", code.value, detail)
        with contextlib.suppress(ConnectionClosed):
            boot = w.Sender(self._key)
            await ws.send(
                boot.frame("error", {"code": code.value, "detail": detail, "ref_n": ref_n})
            )
            close = w.CLOSE_AUTH_FAILED if code == w.ErrorCode.AUTH_FAILED else w.CLOSE_BAD_HELLO
            await ws.close(close, code.value)

    async def _handshake(self, ws: ServerConnection) -> tuple[_Conn, dict[str, Any]] | None:
        try:
            frame = await asyncio.wait_for(ws.recv(decode=False), w.HANDSHAKE_TIMEOUT_S)
        except (TimeoutError, ConnectionClosed):
            return None
        if not isinstance(frame, bytes):
            await self._refuse_hello(
                ws, w.ErrorCode.MALFORMED, "text message; frames are binary", 0
            )
            return None
        try:
            hello = w.unseal(self._key, frame)
            if hello["type"] != "hello":
                raise w.ProtocolError(w.ErrorCode.NOT_READY, f"{hello['type']} before hello")
            w.validate_client(hello)
        except w.ProtocolError as e:
            code = w.ErrorCode.AUTH_FAILED if e.code == w.ErrorCode.BAD_TAG else e.code
            await self._refuse_hello(ws, code, e.detail, 0)
            return None
        if w.PROTOCOL_VERSION not in hello["versions"]:
            detail = f"device speaks v1, client offered {hello['versions']}"
            await self._refuse_hello(ws, w.ErrorCode.BAD_VERSION, detail, hello["n"])
            return None
        device_nonce = w.new_nonce()
        self.state.begin()
        snap = self.state.snapshot()
        welcome = {
            "version": w.PROTOCOL_VERSION, "device_id": self.device_id, "firmware": FIRMWARE,
            "boot_id": self.boot_id, "client_nonce": hello["client_nonce"],
            "device_nonce": device_nonce.hex(), "bounds": self.bounds.to_wire(),
            "safe_params": self.state.safe.to_wire(), "units": dict(w.UNITS),
            **welcome_fields(self.everyday), "sample_rate_hz": self.sample_rate_hz,
            "heartbeat_interval_ms": int(w.HEARTBEAT_INTERVAL_S * 1000),
            "heartbeat_timeout_ms": int(w.HEARTBEAT_TIMEOUT_S * 1000),
            "last_seq": self._last_ack["seq"] if self._last_ack else 0, **snap,
        }  # fmt: skip
        try:
            await ws.send(w.Sender(self._key).frame("welcome", welcome))
        except ConnectionClosed:
            return None
        key = w.derive_session_key(self._key, bytes.fromhex(hello["client_nonce"]), device_nonce)
        conn = _Conn(ws, key)
        conn.sender.n = 1  # the welcome was frame 1 of this direction
        self.audit.write(
            "hello", client_id=hello["client_id"], state=snap["state"], latched=snap["latched"]
        )
        return conn, hello

    async def _handle(self, ws: ServerConnection) -> None:
        got = await self._handshake(ws)
        if got is None:
            return
        conn, hello = got
        old, self._active = self._active, conn
        self.stats.connections += 1
        if old is not None:  # the old peer is presumed dead: do not wait for its closing handshake
            t = asyncio.create_task(old.ws.close(w.CLOSE_REPLACED, "replaced by a new connection"))
            self._tasks.add(t)
            t.add_done_callback(self._tasks.discard)
            self._loop.call_later(0.5, old.ws.transport.abort)
        if hello["boot_id"] == self.boot_id:
            for c in self.state.cycles_between(hello["resume_from"])[: w.RESEND_MAX]:
                conn.post("cycle", c)
        with self.state.lock:
            hold, detail = self.state.fault_hold, self.state.fault_detail
        if hold is not None:  # why the knee is stopped, for a client that was not linked then
            conn.post("fault", {"code": hold, "detail": detail, "fatal": True}, urgent=True)
        tasks = [asyncio.create_task(conn.run_outbox()), asyncio.create_task(self._heartbeat(conn))]
        try:
            async for frame in ws:
                if isinstance(frame, bytes):  # text messages are ignored
                    self._receive(conn, frame)
        except ConnectionClosed:
            pass
        finally:
            for t in tasks:
                t.cancel()
            if self._active is conn:
                self._active = None

    async def _heartbeat(self, conn: _Conn) -> None:
        while True:
            await asyncio.sleep(w.HEARTBEAT_INTERVAL_S)
            if time.monotonic() - conn.last_rx > w.HEARTBEAT_TIMEOUT_S:
                self.stats.link_losses += 1
                log.warning(
                    "link lost (no valid frame for %.1f s): walking on under the applied set",
                    w.HEARTBEAT_TIMEOUT_S,
                )
                self.audit.write("link_lost", state=self.state.snapshot()["state"])
                conn.ws.transport.abort()
                return
            s = self.state.snapshot()
            hb = {k: s[k] for k in ("state", "applied_seq", "next_cycle", "latched")}
            conn.post("heartbeat", {"t_ms": int(time.monotonic() * 1000), **hb})

    def _receive(self, conn: _Conn, frame: bytes) -> None:
        n = 0
        try:
            msg = w.unseal(conn.key, frame)
            n = msg["n"]
            conn.counter.check(n)
            w.validate_client(msg)
            if msg["type"] == "hello":
                raise w.ProtocolError(
                    w.ErrorCode.UNKNOWN_TYPE, "hello on an authenticated connection"
                )
        except w.ProtocolError as e:
            self.stats.rejected.append((e.code.value, e.detail))
            log.warning("rejected frame: %s %s", e.code.value, e.detail)
            conn.post("error", {"code": e.code.value, "detail": e.detail, "ref_n": n}, urgent=True)
            return
        conn.last_rx = time.monotonic()
        t = msg["type"]
        if t == "stop":
            after = self.state.halt(bool(msg["emergency"]))
            conn.post("stop_ack", {"ref_n": n, "emergency": msg["emergency"], **after}, urgent=True)
            self.audit.write("stop", emergency=msg["emergency"], reason=msg["reason"], **after)
        elif t in ("param_set", "reset_to_safe"):
            conn.post("param_ack", self._param(msg), urgent=True)
        elif t == "resend":
            for c in self.state.cycles_between(msg["from_cycle"], msg["to_cycle"])[: w.RESEND_MAX]:
                conn.post("cycle", c)
        elif t == "get_status":
            conn.post("status", self.state.snapshot())
        elif t in EVERYDAY_TYPES:
            conn.post(*reply(self.everyday, msg))
        elif t == "error":
            log.warning("client reported %s: %s", msg["code"], msg["detail"])

    def _param(self, msg: dict[str, Any]) -> dict[str, Any]:
        seq, reset = msg["seq"], msg["type"] == "reset_to_safe"
        received = None if reset else msg["params"]
        last = self._last_ack
        if last is not None and seq == last["seq"]:  # a retry: the same answer, nothing changes
            ack = {**last, "applied_seq": self.state.snapshot()["applied_seq"], "duplicate": True}
            self.audit.write(msg["type"], seq=seq, params=received, accepted=ack["accepted"],
                             code=ack.get("code"), duplicate=True)  # fmt: skip
            return ack
        if seq == 0 or (last is not None and seq < last["seq"]):
            return self._refuse(
                msg,
                w.ErrorCode.STALE_SEQ,
                f"seq {seq} after {last['seq'] if last else 0}",
                keep=False,
            )
        with self.state.lock:
            latched, hold, not_ready = (
                self.state.latched,
                self.state.fault_hold,
                self.state.not_ready,
            )
        if not_ready:
            return self._refuse(msg, w.ErrorCode.NOT_READY, f"knee not ready: {not_ready}")
        if latched and not reset:
            return self._refuse(
                msg, w.ErrorCode.ESTOPPED, "emergency stop latched; send reset_to_safe"
            )
        if hold is not None:
            return self._refuse(
                msg,
                w.ErrorCode.INTERNAL,
                f"fault {hold} still present; the knee stays on its safe set",
            )
        if reset:
            self.state.reset_to_safe(seq)
            params = self.state.safe
        else:
            params = Params.from_wire(msg["params"])
            bad = self.bounds.violations(params)
            if bad:
                return self._refuse(msg, w.ErrorCode.OUT_OF_BOUNDS, "; ".join(bad))
            self.state.accept(seq, params)
        self._last_ack = {"seq": seq, "accepted": True, "applied_seq": seq}
        self.audit.write(
            msg["type"], seq=seq, params=received, accepted=True, applied=params.to_wire()
        )
        return self._last_ack

    def _refuse(
        self, msg: dict[str, Any], code: w.ErrorCode, detail: str, keep: bool = True
    ) -> dict[str, Any]:
        seq = msg["seq"]
        log.warning("%s %d refused: %s %s", msg["type"], seq, code.value, detail)
        ack = {"seq": seq, "accepted": False, "code": code.value, "detail": detail,
               "applied_seq": self.state.snapshot()["applied_seq"]}  # fmt: skip
        if keep:
            self._last_ack = ack
        self.audit.write(
            msg["type"],
            seq=seq,
            params=msg.get("params"),
            accepted=False,
            code=code.value,
            detail=detail,
        )
        return ack
