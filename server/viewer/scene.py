"""3D walker view: a viser server on 127.0.0.1 showing the body poses of one sim session.

The page embeds it in an iframe, at a URL carrying a per-session token (server.viewer.guard
checks it and the Origin of the WebSocket; nothing is served without one). The viewer
follows one session at a time (the last one asked for by GET /api/sessions/{id}/viewer).
It subscribes to that session's bus messages; its bus callback only drops the bytes into a
small bounded queue, and a daemon thread decodes `pose` messages and moves the bodies, so a
slow 3D view never slows a session. Bodies are drawn from SimPlant.geometry() of the
session's preset (boxes, spheres, capsules as a box with two end spheres); a body without
geometry shows as a small box.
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
from server.viewer.guard import ViewerGuard, install_guard

log = logging.getLogger("kneetune.viewer")

_DEFAULT_BOX_M = (0.08, 0.08, 0.08)
_COLORS = [(70, 110, 170), (200, 120, 40), (60, 150, 80), (140, 80, 190), (120, 120, 120)]


class Viewer3D:
    """The viser server plus the thread that applies pose messages to the scene."""

    def __init__(self, bus: Bus, port: int = 8081, host: str = "127.0.0.1") -> None:
        self._bus = bus
        self.guard = ViewerGuard()
        with install_guard(self.guard):
            self.server = viser.ViserServer(
                host=host, port=port, label="kneetune walker", verbose=False
            )
        self.port = int(self.server.get_port())
        self.host = host
        self.guard.origin = self.origin
        self.server.scene.set_up_direction("+z")
        self.server.gui.configure_theme(show_logo=False, show_share_button=False)
        # viser shows its developer controls (ws URL, Save Canvas, Dev Settings, scene tree)
        # only while the panel has no GUI of its own: a one-line status takes their place.
        self.status = self.server.gui.add_markdown("**kneetune walker** · waiting for a session")
        self.server.initial_camera.position = (0.9, -4.2, 1.2)
        self.server.initial_camera.look_at = (0.45, 0.0, 0.8)  # whole walker, left of the status
        self.server.scene.add_grid("/ground", width=6.0, height=2.0, cell_size=0.25)
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=64)
        self._playback: tuple[list[str], Any, float] | None = None
        self.frames_shown = 0  # pose frames applied so far (for tests and the status line)
        self._sub: Subscription | None = None
        self._lock = threading.Lock()
        self.session_id: str | None = None
        self._bodies: dict[str, Any] = {}
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="viser-poses", daemon=True)
        self._thread.start()

    @property
    def origin(self) -> str:
        """scheme://host:port of the view (the dashboard's CSP lets the page frame it)."""
        return f"http://{self.host}:{self.port}"

    @property
    def url(self) -> str:
        """The bare view URL: refused without a token (see url_for)."""
        return f"{self.origin}/"

    def url_for(self, session_id: str) -> str:
        """A URL of the view carrying a fresh token for session_id (server.viewer.guard)."""
        return f"{self.origin}/t/{self.guard.issue(session_id)}/"

    def watch(self, session_id: str, geometry: list[dict[str, Any]] | None = None) -> None:
        """Follow session_id's pose messages (no-op when it is already followed); geometry
        (SimPlant.geometry()) shapes the bodies."""
        with self._lock:
            if self.session_id == session_id:
                return
            if geometry:
                self.set_geometry(geometry)
            if self._sub is not None:
                self._sub.close()
            self.session_id = session_id
            self._sub = self._bus.subscribe(session_id, self._deliver, replay=False)
            self.status.content = f"**kneetune walker** · session {session_id[:8]}"

    def _deliver(self, data: bytes) -> None:
        if b'"type":"pose"' not in data:
            return
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(data)

    def offer(self, session_id: str, bodies: list[str], frames: Any, rate_hz: float) -> None:
        """Pose frames (n, bodies, 7: pos m + quat wxyz) of a walk, to play back at rate_hz;
        ignored unless session_id is the followed session. Never blocks the caller."""
        if session_id != self.session_id:
            return
        self._playback = (bodies, frames, rate_hz)
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(b"")  # wake the thread

    def _run(self) -> None:
        while True:
            data = self._queue.get()
            if data is None:
                return
            try:
                if data:
                    self.apply(orjson.loads(data))
                self._play()
            except Exception:  # a bad frame must not stop the view
                log.exception("could not apply a pose message")

    def _play(self) -> None:
        """Play the latest offered walk frame by frame until it ends or a newer one comes."""
        while self._playback is not None:
            bodies, frames, rate_hz = self._playback
            self._playback = None
            for f in frames:
                if self._playback is not None or self._stopping.is_set():
                    break
                self.apply({"bodies": bodies, "pos_m": f[:, :3], "quat_wxyz": f[:, 3:]})
                self._stopping.wait(1.0 / rate_hz)

    def set_geometry(self, geoms: list[dict[str, Any]]) -> None:
        """Build the walker from SimPlant.geometry(): a frame per body and, in it, a box
        (box geoms), a sphere (sphere geoms) or a box with two end spheres (capsules)."""
        for h in self._bodies.values():
            h.remove()
        self._bodies = {}
        for i, g in enumerate(geoms):
            body, kind = str(g["body"]), str(g["type"])
            if body == "world" or kind not in ("box", "sphere", "capsule"):
                continue
            frame = self._bodies.get(body)
            if frame is None:
                frame = self.server.scene.add_frame(f"/walker/{body}", show_axes=False)
                self._bodies[body] = frame
            rgba = g.get("rgba") or [0.6, 0.6, 0.6, 1.0]
            color = (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))
            size = [float(v) for v in g["size"]]
            pos = (float(g["pos"][0]), float(g["pos"][1]), float(g["pos"][2]))
            q = [float(v) for v in g["quat"]]
            quat = (q[0], q[1], q[2], q[3])
            name = f"/walker/{body}/g{i}"
            if kind == "box":
                dims = (2 * size[0], 2 * size[1], 2 * size[2])
                self.server.scene.add_box(
                    name, color=color, dimensions=dims, position=pos, wxyz=quat
                )
            elif kind == "sphere":
                self.server.scene.add_icosphere(name, radius=size[0], color=color, position=pos)
            else:  # capsule along the geom's local z: radius size[0], half-length size[1]
                r, half = size[0], size[1]
                grp = self.server.scene.add_frame(name, show_axes=False, position=pos, wxyz=quat)
                self.server.scene.add_box(
                    f"{name}/mid", color=color, dimensions=(2 * r, 2 * r, 2 * half)
                )
                for k, z in enumerate((-half, half)):
                    self.server.scene.add_icosphere(
                        f"{name}/end{k}", radius=r, color=color, position=(0.0, 0.0, z)
                    )
                del grp

    def apply(self, msg: dict[str, Any]) -> None:
        """Move the bodies to one pose frame (pos_m, quat_wxyz per body). Positions are taken
        relative to the first body's forward (x) position, so the walker stays in view as on
        a treadmill. Bodies without geometry get a small box."""
        bodies = msg.get("bodies") or []
        raw_pos, raw_quat = msg.get("pos_m"), msg.get("quat_wxyz")
        pos = np.asarray([] if raw_pos is None else raw_pos, dtype=np.float64).reshape(-1, 3)
        quat = np.asarray([] if raw_quat is None else raw_quat, dtype=np.float64).reshape(-1, 4)
        if len(pos):
            pos = pos - np.array([pos[0, 0], 0.0, 0.0])
            self.frames_shown += 1
        for i, name in enumerate(bodies):
            handle = self._bodies.get(name)
            if handle is None:
                handle = self.server.scene.add_frame(f"/walker/{name}", show_axes=False)
                self.server.scene.add_box(
                    f"/walker/{name}/marker",
                    color=_COLORS[i % len(_COLORS)],
                    dimensions=_DEFAULT_BOX_M,
                )
                self._bodies[name] = handle
            if i < len(pos):
                handle.position = tuple(pos[i])
            if i < len(quat):
                handle.wxyz = tuple(quat[i])

    def stop(self) -> None:
        self._stopping.set()
        with self._lock:
            if self._sub is not None:
                self._sub.close()
                self._sub = None
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(None)
        self.guard.revoke_all()
        self.server.stop()
