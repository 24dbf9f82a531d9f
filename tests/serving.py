"""Run the dashboard on uvicorn in a background thread (browser tests, benchmarks).

`serve_in_thread(app)` binds 127.0.0.1 on a free port, waits until uvicorn accepts
connections and yields the base URL; leaving the block stops the server and joins the thread.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import uvicorn
from fastapi import FastAPI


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
    end = time.monotonic() + timeout_s
    while not server.started:
        if time.monotonic() > end or not thread.is_alive():
            server.should_exit = True
            raise RuntimeError(f"uvicorn did not start on port {port}")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout_s)
