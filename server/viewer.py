"""3D walker view: a viser server on 127.0.0.1 showing the body poses of one sim session.

The page embeds it in an iframe. The viewer follows one session at a time (the last one
asked for by GET /api/sessions/{id}/viewer). It subscribes to that session's bus messages;
its bus callback only drops the bytes into a small bounded queue, and a daemon thread decodes
`pose` messages and moves the bodies, so a slow 3D view never slows a session. Bodies are
drawn from the first pose message (a box per body, sized from `geometry` when the message or
the plant provides it, otherwise a small default box).
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from typing import Any

import numpy as np
import orjson
import viser

from app.bus import Bus, Subscription

log = logging.getLogger("kneetune.viewer")

_DEFAULT_BOX_M = (0.08, 0.08, 0.08)
_COLORS = [(70, 110, 170), (200, 120, 40), (60, 150, 80), (140, 80, 190), (120, 120, 120)]


class Viewer3D:
    """The viser server plus the thread that applies pose messages to the scene."""

    def __init__(self, bus: Bus, port: int = 8081, host: str = "127.0.0.1") -> None:
        self._bus = bus
        self.server = viser.ViserServer(
            host=host, port=port, label="kneetune walker", verbose=False
        )
        self.port = int(self.server.get_port())
        self.host = host
        self.server.scene.set_up_direction("+z")
        self.server.scene.add_grid("/ground", width=6.0, height=2.0, cell_size=0.25)
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=64)
        self._sub: Subscription | None = None
        self._lock = threading.Lock()
        self.session_id: str | None = None
        self._bodies: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._run, name="viser-poses", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def watch(self, session_id: str) -> None:
        """Follow session_id's pose messages (no-op when it is already followed)."""
        with self._lock:
            if self.session_id == session_id:
                return
            if self._sub is not None:
                self._sub.close()
            self.session_id = session_id
            self._sub = self._bus.subscribe(session_id, self._deliver, replay=False)

    def _deliver(self, data: bytes) -> None:
        if b'"type":"pose"' not in data:
            return
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(data)

    def _run(self) -> None:
        while True:
            data = self._queue.get()
            if data is None:
                return
            try:
                self.apply(orjson.loads(data))
            except Exception:  # a bad frame must not stop the view
                log.exception("could not apply a pose message")

    def apply(self, msg: dict[str, Any]) -> None:
        """Create bodies on first sight, then move them (pos_m, quat_wxyz per body)."""
        bodies = msg.get("bodies") or []
        geometry = msg.get("geometry") or {}
        pos = np.asarray(msg.get("pos_m") or [], dtype=np.float64).reshape(-1, 3)
        quat = np.asarray(msg.get("quat_wxyz") or [], dtype=np.float64).reshape(-1, 4)
        for i, name in enumerate(bodies):
            handle = self._bodies.get(name)
            if handle is None:
                dims = tuple(geometry.get(name, {}).get("size_m", _DEFAULT_BOX_M))
                handle = self.server.scene.add_box(
                    f"/walker/{name}", color=_COLORS[i % len(_COLORS)], dimensions=dims
                )
                self._bodies[name] = handle
            if i < len(pos):
                handle.position = tuple(pos[i])
            if i < len(quat):
                handle.wxyz = tuple(quat[i])

    def stop(self) -> None:
        with self._lock:
            if self._sub is not None:
                self._sub.close()
                self._sub = None
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(None)
        self.server.stop()
