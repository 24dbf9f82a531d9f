"""Device emulator: a Plant (the MuJoCo walker) behind the device protocol v1 server side.

DeviceEmulator runs a WebSocket server on its own asyncio loop thread and a Walker thread.
It enforces everything a real controller must: the pairing key (and the proof of it: a hello
changes nothing until the peer's first frame under the session key arrives, so a replayed
hello can neither displace the controlling connection nor start the knee), frame tags and
counters,
the declared bounds (an out-of-bounds param_set is refused with OUT_OF_BOUNDS and never
reaches the plant), the emergency-stop latch and the heartbeat timeout. It records what it
received and rejected so that tests can audit the wire. Spec: docs/device-protocol.md.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from app.device import messages as m
from app.device.errors import ErrorCode, ProtocolError
from app.device.everyday import EverydayFile
from app.device.loopthread import LoopThread
from app.device.protocol import (
    HANDSHAKE_TIMEOUT_S,
    HEARTBEAT_INTERVAL_S,
    HEARTBEAT_TIMEOUT_S,
    MAX_FRAME_BYTES,
    PROTOCOL_VERSION,
    RESEND_MAX,
    SUBPROTOCOL,
    FrameCounter,
    Outbox,
    Sender,
    derive_session_key,
    new_nonce,
    pairing_key_bytes,
    unseal,
)
from app.device.walker import Walker
from plant.protocol import EVERYDAY_SET, Plant

log = logging.getLogger(__name__)

CLOSE_AUTH_FAILED = 4401
CLOSE_BAD_HELLO = 4400
CLOSE_REPLACED = 4409


@dataclass
class EmulatorLog:
    """What the emulated device saw: accepted and refused parameter sets, rejected frames."""

    received: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    """(type, fields) of every valid client frame except heartbeats, in arrival order."""
    accepted: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    refused: list[tuple[int, str, str]] = field(default_factory=list)
    rejected: list[tuple[str, str]] = field(default_factory=list)
    connections: int = 0


class _Conn:
    """One authenticated connection: its outbox, the peer's frame counter, last receipt."""

    def __init__(self, ws: ServerConnection, key: bytes) -> None:
        self.ws = ws
        self.key = key
        self.outbox = Outbox(Sender(key), ws.send)
        self.counter = FrameCounter()
        self.last_rx = time.monotonic()

    def post(self, type_: str, fields: dict[str, Any], urgent: bool = False) -> None:
        self.outbox.post(type_, fields, urgent)


class DeviceEmulator:
    """Serve `plant` as a device on ws://host:port (port 0 picks a free one).

    start() returns once listening; address is then the URL for DeviceLinkPlant.
    close() stops the server, the walker and the plant.
    """

    def __init__(
        self,
        plant: Plant,
        pairing_key: str,
        host: str = "127.0.0.1",
        port: int = 0,
        device_id: str = "kneetune-emulator",
        firmware: str = "emulator-1.0",
        everyday_path: str | os.PathLike[str] | None = None,
    ) -> None:
        """everyday_path: a file that stores the everyday set across restarts (capability
        everyday_set; the knee walks on it after power-up); None: no such capability."""
        self._key = pairing_key_bytes(pairing_key)
        self.host, self.port = host, port
        self.device_id, self.firmware = device_id, firmware
        self.boot_id = uuid.uuid4().hex
        self.log = EmulatorLog()
        self.everyday = (
            None if everyday_path is None else EverydayFile(everyday_path, plant.describe().bounds)
        )
        boot = None if self.everyday is None else self.everyday.load()
        self.walker = Walker(plant, self._on_cycle, self._on_fault, boot_params=boot)
        self.desc = self.walker.desc
        self._lt = LoopThread("device-emulator")
        self._loop = self._lt.loop
        self._server: Server | None = None
        self._active: _Conn | None = None
        self._last_ack: dict[str, Any] | None = None
        self._closing_tasks: set[asyncio.Task[None]] = set()

    @property
    def address(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> DeviceEmulator:
        self._lt.start()
        self._lt.run(self._listen())
        self.walker.start()
        return self

    @property
    def has_client(self) -> bool:
        """Whether an authenticated client connection is open now."""
        return self._active is not None

    def close(self) -> None:
        """Stop serving; connections are closed without goodbye (like a powered-off knee)."""
        if not self._loop.is_closed():
            with contextlib.suppress(Exception):
                self._lt.run(self._shutdown())
            self._lt.close()
        self.walker.close()

    def press_estop(self, detail: str = "stop button pressed on the knee") -> None:
        """The knee's own emergency-stop button (test hook): latch now, on the safe set, and
        report it as fault ESTOP (fatal); heartbeats then carry latched: true."""
        self.walker.halt(emergency=True)
        self._on_fault("ESTOP", detail, True)

    def inject_fault(self, code: str, detail: str, fatal: bool) -> None:
        """Report a device fault (test hook). A fatal one stops walking on the safe set, as
        a controller does when it needs attention."""
        if fatal:
            self.walker.halt(emergency=False)
        self._on_fault(code, detail, fatal)

    def sever(self) -> None:
        """Abort the current connection (test hook for a dropped cable)."""
        conn = self._active
        if conn is not None:
            self._lt.call(conn.ws.transport.abort)

    async def _listen(self) -> None:
        self._server = await serve(
            self._handle, self.host, self.port, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            compression=None, ping_interval=None, max_size=MAX_FRAME_BYTES, close_timeout=0.5,
        )  # fmt: skip
        self.port = self._server.sockets[0].getsockname()[1]

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close(close_connections=False)
            for ws in list(self._server.connections):
                ws.transport.abort()
            await self._server.wait_closed()

    # ---- walker callbacks (walker thread) -------------------------------------------------
    def _on_cycle(self, wire: dict[str, Any]) -> None:
        self._lt.call(self._post_active, "cycle", wire, False)

    def _on_fault(self, code: str, detail: str, fatal: bool) -> None:
        fields = {"code": code, "detail": detail, "fatal": fatal}
        self._lt.call(self._post_active, "fault", fields, True)

    def _post_active(self, type_: str, fields: dict[str, Any], urgent: bool) -> None:
        if self._active is not None:
            self._active.post(type_, fields, urgent)

    # ---- connection ------------------------------------------------------------------------
    async def _handshake(self, ws: ServerConnection) -> tuple[_Conn, dict[str, Any]] | None:
        boot = Sender(self._key)
        try:
            frame = await asyncio.wait_for(ws.recv(decode=False), HANDSHAKE_TIMEOUT_S)
            first = unseal(self._key, bytes(frame))
            if first["type"] != "hello":
                raise ProtocolError(ErrorCode.NOT_READY, f"{first['type']} before hello")
            hello = m.validate(first, frozenset({"hello"}))
            if len(hello["client_nonce"]) != 32:
                raise ProtocolError(ErrorCode.BAD_FIELD, "client_nonce: need 32 hex digits")
            client_nonce = bytes.fromhex(hello["client_nonce"])
        except ProtocolError as e:
            code = ErrorCode.AUTH_FAILED if e.code == ErrorCode.BAD_TAG else e.code
            self.log.rejected.append((code.value, e.detail))
            log.warning("handshake rejected: %s %s", code.value, e.detail)
            await ws.send(boot.frame("error", code=code.value, detail=e.detail, ref_n=0))
            closing = CLOSE_AUTH_FAILED if code == ErrorCode.AUTH_FAILED else CLOSE_BAD_HELLO
            await ws.close(closing, code.value)
            return None
        except ValueError:
            await ws.close(CLOSE_BAD_HELLO, "BAD_FIELD client_nonce")
            return None
        except (TimeoutError, ConnectionClosed):
            return None
        if PROTOCOL_VERSION not in hello["versions"]:
            detail = f"device speaks v{PROTOCOL_VERSION}, client offered {hello['versions']}"
            await ws.send(boot.frame("error", code="BAD_VERSION", detail=detail, ref_n=hello["n"]))
            await ws.close(CLOSE_BAD_HELLO, "BAD_VERSION")
            return None
        device_nonce = new_nonce()
        snap = self.walker.snapshot()  # a hello changes nothing: walking starts on the proof
        await ws.send(
            boot.frame(
                "welcome", version=PROTOCOL_VERSION, device_id=self.device_id,
                firmware=self.firmware, boot_id=self.boot_id, client_nonce=hello["client_nonce"],
                device_nonce=device_nonce.hex(), bounds=self.desc.bounds.to_mapping(),
                safe_params=self.desc.safe_params.to_mapping(), units=dict(self.desc.units),
                capabilities=self._capabilities(), **self._everyday_field(),
                sample_rate_hz=self.desc.sample_rate_hz,
                heartbeat_interval_ms=int(HEARTBEAT_INTERVAL_S * 1000),
                heartbeat_timeout_ms=int(HEARTBEAT_TIMEOUT_S * 1000),
                last_seq=self._last_ack["seq"] if self._last_ack else 0, **snap,
            )
        )  # fmt: skip
        return _Conn(ws, derive_session_key(self._key, client_nonce, device_nonce)), hello

    def _capabilities(self) -> list[str]:
        caps = [*self.desc.capabilities, "resend", "estop_latch"]
        return caps if self.everyday is None else [*caps, EVERYDAY_SET]

    def _everyday_field(self) -> dict[str, Any]:
        """The welcome's everyday_params (only with capability everyday_set)."""
        if self.everyday is None:
            return {}
        held = self.everyday.load()
        return {"everyday_params": None if held is None else held.to_mapping()}

    def _everyday_reply(self, msg: dict[str, Any]) -> dict[str, Any] | None:
        """The `everyday` answer to everyday_store / everyday_get; None without the
        capability (the frame is then an unknown type for this device)."""
        if self.everyday is None:
            return None
        n = msg["n"]
        if msg["type"] == "everyday_get":
            held = self.everyday.load()
            return {"ref_n": n, "accepted": True,
                    "params": None if held is None else held.to_mapping()}  # fmt: skip
        params = m.params_from_wire(msg["params"])
        bad = self.desc.bounds.violations(params)
        if bad:
            return {"ref_n": n, "accepted": False, "code": ErrorCode.OUT_OF_BOUNDS.value,
                    "detail": "; ".join(bad), "params": None}  # fmt: skip
        try:
            stored = self.everyday.store(params)
        except OSError as e:
            return {"ref_n": n, "accepted": False, "code": ErrorCode.INTERNAL.value,
                    "detail": f"everyday set not stored: {e}", "params": None}  # fmt: skip
        return {"ref_n": n, "accepted": True, "params": stored.to_mapping()}

    async def _proof(self, ws: ServerConnection, conn: _Conn) -> bytes | None:
        """The peer's first frame after the welcome, if it is tagged with the session key
        (which only a holder of the pairing key can derive); None (and the connection
        closed with 4401) otherwise. Until then the device's state and its controlling
        connection are untouched, so a replayed hello achieves nothing."""
        try:
            frame = await asyncio.wait_for(ws.recv(decode=False), HANDSHAKE_TIMEOUT_S)
            msg = unseal(conn.key, bytes(frame))
            conn.counter.check(msg["n"])
            m.validate(msg, m.CLIENT_TYPES)
        except (TimeoutError, ConnectionClosed):
            with contextlib.suppress(ConnectionClosed):
                await ws.close(CLOSE_AUTH_FAILED, "no proof of the pairing key")
            return None
        except ProtocolError as e:
            self.log.rejected.append((ErrorCode.AUTH_FAILED.value, f"no proof: {e.detail}"))
            log.warning("peer did not prove the pairing key: %s %s", e.code.value, e.detail)
            with contextlib.suppress(ConnectionClosed):
                await ws.close(CLOSE_AUTH_FAILED, "AUTH_FAILED")
            return None
        return bytes(frame)

    async def _handle(self, ws: ServerConnection) -> None:
        got = await self._handshake(ws)
        if got is None:
            return
        conn, hello = got
        first = await self._proof(ws, conn)
        if first is None:
            return
        conn.counter = FrameCounter()  # the proof frame is processed below like any other
        self.walker.begin()
        old, self._active = self._active, conn
        self.log.connections += 1
        if old is not None:
            # the old peer is presumed dead: do not wait for its closing handshake
            task = asyncio.create_task(old.ws.close(CLOSE_REPLACED, "replaced by a new connection"))
            self._closing_tasks.add(task)
            task.add_done_callback(self._closing_tasks.discard)
            self._loop.call_later(0.5, old.ws.transport.abort)
        if hello.get("boot_id") == self.boot_id:
            for c in self.walker.cycles_between(hello["resume_from"])[:RESEND_MAX]:
                conn.post("cycle", c)
        tasks = [asyncio.create_task(conn.outbox.run()), asyncio.create_task(self._heartbeat(conn))]
        self._receive(conn, first)
        try:
            async for frame in ws:
                if isinstance(frame, bytes):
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
            await asyncio.sleep(HEARTBEAT_INTERVAL_S)
            if time.monotonic() - conn.last_rx > HEARTBEAT_TIMEOUT_S:
                log.warning("client heartbeat lost; keeping applied parameters, closing link")
                conn.ws.transport.abort()  # a silent peer will not answer a closing handshake
                return
            conn.post("heartbeat", {"t_ms": int(time.monotonic() * 1000), **self._hb_fields()})

    def _hb_fields(self) -> dict[str, Any]:
        s = self.walker.snapshot()
        return {k: s[k] for k in ("state", "applied_seq", "next_cycle", "latched")}

    def _receive(self, conn: _Conn, frame: bytes) -> None:
        n = 0
        try:
            msg = unseal(conn.key, frame)
            n = msg["n"]
            conn.counter.check(n)
            m.validate(msg, m.CLIENT_TYPES)
        except ProtocolError as e:
            self.log.rejected.append((e.code.value, e.detail))
            log.warning("rejected frame: %s %s", e.code.value, e.detail)
            conn.post("error", {"code": e.code.value, "detail": e.detail, "ref_n": n}, True)
            return
        conn.last_rx = time.monotonic()
        type_ = msg["type"]
        if type_ != "heartbeat":
            fields = {k: v for k, v in msg.items() if k not in ("v", "type", "n")}
            self.log.received.append((type_, fields))
        if type_ == "stop":
            self.walker.halt(bool(msg["emergency"]))
            s = self.walker.snapshot()
            conn.post(
                "stop_ack",
                {"ref_n": n, "emergency": msg["emergency"], "latched": s["latched"],
                 "state": s["state"]},
                urgent=True,
            )  # fmt: skip
        elif type_ in ("param_set", "reset_to_safe"):
            conn.post("param_ack", self._param(msg), urgent=True)
        elif type_ == "resend":
            for c in self.walker.cycles_between(msg["from_cycle"], msg["to_cycle"])[:RESEND_MAX]:
                conn.post("cycle", c)
        elif type_ == "get_status":
            conn.post("status", self.walker.snapshot())
        elif type_ in ("everyday_store", "everyday_get"):
            reply = self._everyday_reply(msg)
            if reply is None:
                detail = f"{type_}: this device has no capability {EVERYDAY_SET}"
                conn.post("error", {"code": "UNKNOWN_TYPE", "detail": detail, "ref_n": n})
            else:
                conn.post("everyday", reply)
        elif type_ == "error":
            log.warning("client reported %s: %s", msg["code"], msg["detail"])

    def _param(self, msg: dict[str, Any]) -> dict[str, Any]:
        seq = msg["seq"]
        last = self._last_ack
        if last is not None and seq == last["seq"]:
            return {**last, "applied_seq": self.walker.snapshot()["applied_seq"], "duplicate": True}
        if (last is not None and seq < last["seq"]) or seq == 0:
            return self._refuse(seq, ErrorCode.STALE_SEQ, f"seq {seq} after {last and last['seq']}")
        reset = msg["type"] == "reset_to_safe"
        if self.walker.snapshot()["latched"] and not reset:
            return self._refuse(
                seq, ErrorCode.ESTOPPED, "emergency stop latched; send reset_to_safe"
            )
        if reset:
            params = self.desc.safe_params
        else:
            try:
                params = m.params_from_wire(msg["params"])
            except ProtocolError as e:
                return self._refuse(seq, e.code, e.detail)
            bad = self.desc.bounds.violations(params)
            if bad:
                return self._refuse(seq, ErrorCode.OUT_OF_BOUNDS, "; ".join(bad))
        applied = self.walker.accept(seq, params, clear_latch=reset)
        self.log.accepted.append((seq, params.to_mapping()))
        self._last_ack = {"seq": seq, "accepted": True, "applied_seq": applied}
        return self._last_ack

    def _refuse(self, seq: int, code: ErrorCode, detail: str) -> dict[str, Any]:
        self.log.refused.append((seq, code.value, detail))
        log.warning("param_set %d refused: %s %s", seq, code.value, detail)
        ack = {
            "seq": seq, "accepted": False, "code": code.value, "detail": detail,
            "applied_seq": self.walker.snapshot()["applied_seq"],
        }  # fmt: skip
        if code != ErrorCode.STALE_SEQ:
            self._last_ack = ack
        return ack
