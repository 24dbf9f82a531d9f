"""Fault-injection proxy for the device link: drops, delays, duplicates, corrupts frames.

FaultProxy sits between DeviceLinkPlant and a device (or the emulator), forwarding every
WebSocket message in both directions. Faults are drawn from a seeded numpy Generator so a
test run is reproducible in its fault pattern. `blackhole` swallows everything while keeping
the TCP connection open (a heartbeat-loss scenario); sever() drops the connections. The
proxy also audits the client-to-device direction: every param_set it saw on the wire is
kept in `param_sets` so tests can prove that no out-of-bounds command was ever sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import orjson
from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from app.device.loopthread import LoopThread
from app.device.protocol import MAX_FRAME_BYTES, SUBPROTOCOL, TAG_BYTES

log = logging.getLogger(__name__)


@dataclass
class Faults:
    """Per-frame fault probabilities (0..1) and the delay (s) of a delayed frame."""

    drop_p: float = 0.0
    duplicate_p: float = 0.0
    corrupt_p: float = 0.0
    delay_p: float = 0.0
    delay_s: float = 0.05
    blackhole: bool = False


@dataclass
class ProxyLog:
    counts: Counter[str] = field(default_factory=Counter)
    param_sets: list[dict[str, Any]] = field(default_factory=list)


class FaultProxy:
    """Listen on ws://host:port and forward to `upstream` with injected faults."""

    def __init__(self, upstream: str, seed: int = 0, host: str = "127.0.0.1", port: int = 0):
        self.upstream, self.host, self.port = upstream, host, port
        self.faults = Faults()
        self.log = ProxyLog()
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._lt = LoopThread("fault-proxy")
        self._loop = self._lt.loop
        self._server: Server | None = None
        self._pairs: set[tuple[ServerConnection, ClientConnection]] = set()
        self._late: set[asyncio.Future[None]] = set()

    @property
    def address(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> FaultProxy:
        self._lt.start()
        self._lt.run(self._listen())
        return self

    def set(self, **faults: Any) -> None:
        """Replace the fault configuration, e.g. set(drop_p=0.1, corrupt_p=0.05)."""
        with self._lock:
            self.faults = Faults(**faults)

    def sever(self) -> None:
        """Abort every proxied connection (both sides see the TCP connection drop)."""

        def _abort() -> None:
            for a, b in list(self._pairs):
                a.transport.abort()
                b.transport.abort()

        self._lt.call(_abort)

    def close(self) -> None:
        if self._loop.is_closed():
            return
        self.sever()
        with contextlib.suppress(Exception):
            self._lt.run(self._shutdown())
        self._lt.close()

    async def _listen(self) -> None:
        self._server = await serve(
            self._handle, self.host, self.port, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            compression=None, ping_interval=None, max_size=MAX_FRAME_BYTES,
        )  # fmt: skip
        self.port = self._server.sockets[0].getsockname()[1]

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close(close_connections=False)
            await self._server.wait_closed()

    async def _handle(self, client: ServerConnection) -> None:
        try:
            device = await connect(
                self.upstream, subprotocols=[SUBPROTOCOL], compression=None,  # type: ignore[list-item]
                ping_interval=None, proxy=None, max_size=MAX_FRAME_BYTES, open_timeout=3,
            )  # fmt: skip
        except (OSError, TimeoutError, ConnectionClosed) as e:
            log.info("upstream %s unreachable: %r", self.upstream, e)
            self.log.counts["upstream_unreachable"] += 1
            client.transport.abort()
            return
        pair = (client, device)
        self._pairs.add(pair)
        tasks = [
            asyncio.create_task(self._pump(client, device, "c2d")),
            asyncio.create_task(self._pump(device, client, "d2c")),
        ]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            self._pairs.discard(pair)
            client.transport.abort()
            device.transport.abort()

    def _audit(self, frame: bytes) -> None:
        with contextlib.suppress(orjson.JSONDecodeError, UnicodeDecodeError):
            msg = orjson.loads(frame[TAG_BYTES:])
            if isinstance(msg, dict) and msg.get("type") == "param_set":
                self.log.param_sets.append(msg)

    async def _pump(self, src: Any, dst: Any, direction: str) -> None:
        async for frame in src:
            with self._lock:
                f = self.faults
                r = self._rng.random(4)
                pos = int(self._rng.integers(0, max(1, len(frame))))
            if direction == "c2d" and isinstance(frame, bytes):
                self._audit(frame)
            if f.blackhole or r[0] < f.drop_p:
                self.log.counts[f"{direction}_dropped"] += 1
                continue
            if r[1] < f.corrupt_p and isinstance(frame, bytes):
                b = bytearray(frame)
                b[pos] ^= 0x5A
                frame = bytes(b)
                self.log.counts[f"{direction}_corrupted"] += 1
            copies = 2 if r[2] < f.duplicate_p else 1
            if copies == 2:
                self.log.counts[f"{direction}_duplicated"] += 1
            if r[3] < f.delay_p:
                self.log.counts[f"{direction}_delayed"] += 1
                self._loop.call_later(f.delay_s, self._late_send, dst, frame, copies)
                continue
            self.log.counts[f"{direction}_forwarded"] += 1
            for _ in range(copies):
                await dst.send(frame)

    def _late_send(self, dst: Any, frame: Any, copies: int) -> None:
        async def go() -> None:
            with contextlib.suppress(ConnectionClosed):
                for _ in range(copies):
                    await dst.send(frame)

        task = asyncio.ensure_future(go())
        self._late.add(task)
        task.add_done_callback(self._late.discard)
