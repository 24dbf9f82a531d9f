"""ASGI middleware checking every JSON request body at the edge, before any handler.

FastAPI parses bodies with the standard library, which accepts NaN and Infinity (later
stored as null) and lone UTF-16 surrogates such as "\\ud800" (which no UTF-8 database column
can hold). This middleware parses each JSON body once with orjson, which refuses both, and
checks its nesting depth iteratively; a body that fails gets the API's one problem shape
(422, code invalid_json) and never reaches a handler. Sizes are BodyLimit's job (outside).
"""

from __future__ import annotations

from typing import Any

import orjson
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.problems import problem

MAX_JSON_DEPTH = 32
"""Deepest nesting of objects and arrays accepted in a request body."""


def json_depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value (a scalar is 0), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
            deepest = max(deepest, d + 1)
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
            deepest = max(deepest, d + 1)
    return deepest


def _is_json(scope: Scope) -> bool:
    for name, value in scope.get("headers", []):
        if name == b"content-type":
            media = value.split(b";")[0].strip().lower()
            return media == b"application/json" or media.endswith(b"+json")
    return True  # FastAPI reads a body without Content-Type as JSON too


class JsonGuard:
    """Refuse JSON bodies that are not strict JSON (NaN, Infinity, lone surrogates, invalid
    UTF-8) or nest deeper than max_depth, with a 422 problem."""

    def __init__(self, app: ASGIApp, max_depth: int = MAX_JSON_DEPTH) -> None:
        self.app, self.max_depth = app, max_depth

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS", "DELETE"):
            await self.app(scope, receive, send)
            return
        if not _is_json(scope):
            await self.app(scope, receive, send)
            return
        chunks: list[bytes] = []
        while True:
            msg = await receive()
            if msg["type"] == "http.disconnect":
                return
            chunks.append(msg.get("body", b""))
            if not msg.get("more_body"):
                break
        body = b"".join(chunks)
        if body.strip():
            detail = self._check(body)
            if detail is not None:
                await problem(
                    422,
                    "invalid_json",
                    detail,
                    field="body",
                    fix="send strict JSON: UTF-8 text without lone surrogates, finite "
                    f"numbers (no NaN or Infinity), at most {self.max_depth} levels deep",
                )(scope, receive, send)
                return
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _check(self, body: bytes) -> str | None:
        try:
            value = orjson.loads(body)
        except orjson.JSONDecodeError as e:
            return f"the body is not strict JSON: {e}"
        depth = json_depth(value)
        if depth > self.max_depth:
            return f"the body nests {depth} levels deep, above the limit of {self.max_depth}"
        return None
