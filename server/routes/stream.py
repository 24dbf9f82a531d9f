"""WebSocket /api/sessions/{id}/stream: the live messages of one session (stream-messages.md).

The bus serialises each message once; its subscriber callback (called in a session worker
thread) only schedules the same bytes onto this event loop with call_soon_threadsafe, into a
bounded per-viewer queue. A send loop per viewer forwards them unchanged as binary frames. A
viewer who joins late gets the bus's recent history first. A viewer too slow to keep up (queue
full) is closed with code 1013 and reconnects; messages carry `seq`, so it can skip repeats.
Close codes: 4401 not logged in, or the login was revoked while streaming (logout, password
change, deactivation, expiry: server.hardening.revocation), 4403 foreign origin, 4404 unknown
session.
"""

from __future__ import annotations

import asyncio
import contextlib
from urllib.parse import urlsplit

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.accounts import token_digest
from app.errors import NotFoundError
from server.deps import get_ctx, request_token, user_of
from server.hardening.revocation import STREAM_RECHECK_S

router = APIRouter(tags=["stream"])


class ViewerQueue:
    """Bounded queue of serialised messages for one viewer, fed from any thread."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int) -> None:
        self.loop = loop
        self.queue: asyncio.Queue[bytes] = asyncio.Queue(maxsize)
        self.overflowed = asyncio.Event()

    def deliver(self, data: bytes) -> None:
        """Bus callback: never blocks, never touches the queue off the loop thread."""
        with contextlib.suppress(RuntimeError):  # loop already closed: viewer is gone
            self.loop.call_soon_threadsafe(self._put, data)

    def _put(self, data: bytes) -> None:
        try:
            self.queue.put_nowait(data)
        except asyncio.QueueFull:
            self.overflowed.set()
            self.queue.get_nowait()  # wake the sender so that it sees the overflow and closes
            self.queue.put_nowait(data)


def _same_origin(ws: WebSocket) -> bool:
    origin = ws.headers.get("origin")
    if not origin:
        return True  # non-browser clients send no Origin
    return urlsplit(origin).netloc == ws.headers.get("host", "")


async def _send_loop(ws: WebSocket, vq: ViewerQueue) -> None:
    """Forward queued bytes; close with 1013 when the viewer fell too far behind."""
    try:
        while not vq.overflowed.is_set():
            data = await vq.queue.get()
            await ws.send_bytes(data)
            if vq.queue.empty():
                await asyncio.sleep(0)  # let other viewers and the server run between bursts
        await ws.close(code=1013, reason="viewer too slow: reconnect")
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass  # the viewer went away; the receive side ends the handler


async def _until_disconnect(ws: WebSocket) -> None:
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return


async def _until_revoked(ws: WebSocket, revoked: asyncio.Event) -> None:
    """Return once the stream's login is revoked (at once) or no longer resolves (re-checked
    every STREAM_RECHECK_S: expiry, revocation by another process)."""
    ctx = get_ctx(ws)
    while True:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(revoked.wait(), STREAM_RECHECK_S)
        if revoked.is_set() or await asyncio.to_thread(user_of, ws, ctx) is None:
            return


@router.websocket("/api/sessions/{session_id}/stream")
async def stream(ws: WebSocket, session_id: str) -> None:
    """Replay recent history, then forward every new message of the session."""
    ctx = get_ctx(ws)
    await ws.accept()
    if not _same_origin(ws):
        await ws.close(code=4403, reason="foreign origin")
        return
    user = await asyncio.to_thread(user_of, ws, ctx)
    if user is None:
        await ws.close(code=4401, reason="not logged in")
        return
    try:
        await asyncio.to_thread(ctx.store.get_session, session_id)
    except NotFoundError:
        await ws.close(code=4404, reason="unknown session")
        return
    ctx.streams.attach(ctx.accounts)
    live = ctx.streams.add(token_digest(request_token(ws, ctx.server.cookie_name) or ""), user.id)
    vq = ViewerQueue(asyncio.get_running_loop(), ctx.server.stream_queue_messages)
    sub = ctx.bus.subscribe(session_id, vq.deliver, replay=True)
    sender = asyncio.create_task(_send_loop(ws, vq))
    gone = asyncio.create_task(_until_disconnect(ws))
    revoked = asyncio.create_task(_until_revoked(ws, live.revoked))
    try:
        await asyncio.wait({gone, revoked}, return_when=asyncio.FIRST_COMPLETED)
        if revoked.done() and not gone.done():
            sub.close()
            sender.cancel()
            with contextlib.suppress(WebSocketDisconnect, RuntimeError, OSError):
                await ws.close(code=4401, reason="login revoked: log in again")
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        ctx.streams.remove(live)
        sub.close()
        sender.cancel()
        gone.cancel()
        revoked.cancel()
