"""Run the dashboard on uvicorn in a background thread (browser tests, benchmarks).

`serve_in_thread(app)` binds 127.0.0.1 on a free port, waits until uvicorn accepts
connections and yields the base URL; leaving the block stops the server and joins the thread.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import uvicorn
from fastapi import FastAPI

from tests.waiting import wait_for


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def serve_in_thread(
    app: FastAPI, port: int | None = None, timeout_s: float = 20.0
) -> Iterator[str]:
    """Serve app on 127.0.0.1:port (a free one by default); yields "http://127.0.0.1:port"."""
    port = port or free_port()
    config = uvicorn.Config(
        app, host="127.0.0.1", port=port, log_level="warning", ws="websockets-sansio", lifespan="on"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()

    def started() -> bool:
        if not thread.is_alive() and not server.started:
            raise RuntimeError(f"uvicorn ended before it started on port {port}")
        return bool(server.started)

    try:
        wait_for(started, timeout_s, interval_s=0.02, what=f"uvicorn started on port {port}")
    except (AssertionError, RuntimeError):
        server.should_exit = True
        raise
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout_s)
