"""FastAPI dependencies: the shared context and the authenticated user (cookie or bearer)."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends
from starlette.requests import HTTPConnection

from app.accounts import User
from app.errors import ForbiddenError
from server.context import Context
from server.problems import ApiError


def get_ctx(conn: HTTPConnection) -> Context:
    ctx: Context = conn.app.state.ctx
    return ctx


Ctx = Annotated[Context, Depends(get_ctx)]


def _bearer(conn: HTTPConnection) -> str | None:
    """The credentials of an `Authorization: Bearer` header (possibly empty); None when the
    request has no such header, or one of another scheme (`Basic`, ...), which is ignored."""
    auth = conn.headers.get("authorization", "")
    return auth[7:].strip() if auth[:7].lower() == "bearer " else None


def request_token(conn: HTTPConnection, cookie_name: str) -> str | None:
    """The login token of a request: an `Authorization: Bearer` header, else the cookie."""
    bearer = _bearer(conn)
    if bearer is not None:
        return bearer or None
    return conn.cookies.get(cookie_name) or None


def user_of(conn: HTTPConnection, ctx: Context) -> User | None:
    token = request_token(conn, ctx.server.cookie_name)
    return ctx.accounts.resolve_token(token) if token else None


def _foreign_origin(conn: HTTPConnection) -> bool:
    origin = conn.headers.get("origin")
    return bool(origin) and urlsplit(origin).netloc != conn.headers.get("host", "")


async def fast_ctx(conn: HTTPConnection) -> Context:
    """The context, resolved on the event loop (no worker thread needed)."""
    ctx: Context = conn.app.state.ctx
    return ctx


FastCtx = Annotated[Context, Depends(fast_ctx)]


async def fast_user(conn: HTTPConnection, ctx: FastCtx) -> User:
    """current_user resolved on the event loop (one indexed SQLite read), for the routes that
    must never queue behind the worker threads: the emergency stop, login."""
    return current_user(conn, ctx)


def current_user(conn: HTTPConnection, ctx: Ctx) -> User:
    """The logged-in user; 401 problem for an anonymous or expired request. A cookie-borne
    request that changes something must come from this site's own pages (Origin check, on top
    of the SameSite=Lax cookie). The check follows where request_token takes the token from:
    only a `Bearer` header skips it; any other `Authorization` header leaves the cookie in
    use, so the request is checked as a cookie request."""
    cookie_auth = _bearer(conn) is None
    if cookie_auth and conn.scope.get("method") not in (None, "GET", "HEAD", "OPTIONS"):
        if _foreign_origin(conn):
            raise ForbiddenError(
                "request from another site refused",
                fix="use the dashboard's own pages or a bearer token",
                code="foreign_origin",
            )
    user = user_of(conn, ctx)
    if user is None:
        raise ApiError(
            401,
            "not_authenticated",
            "log in first: this route needs a session cookie or a bearer token",
            fix="POST /api/auth/login (browser) or /api/auth/token (REST) with your credentials",
        )
    return user


CurrentUser = Annotated[User, Depends(current_user)]


def admin_user(user: CurrentUser) -> User:
    """The logged-in user if an admin; 403 problem otherwise."""
    if not user.is_admin:
        raise ForbiddenError(
            f"user {user.username!r} is a clinician; this route needs an admin",
            fix="ask an administrator",
        )
    return user


AdminUser = Annotated[User, Depends(admin_user)]
