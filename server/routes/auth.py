"""Login (cookie for the browser, bearer token for REST clients), logout and who am I."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter, Request, Response

from app.accounts import User
from app.errors import AuthError
from server.context import Context
from server.deps import Ctx, CurrentUser, FastCtx, request_token
from server.schemas import PROBLEMS, Credentials, LoginOut, TokenOut, UserOut

T = TypeVar("T")
router = APIRouter(prefix="/api/auth", tags=["auth"], responses=PROBLEMS)


def _authenticate(ctx: Context, body: Credentials, request: Request) -> User:
    """Check credentials under the login throttle (server.hardening.throttle: 429 with Retry-After
    once the (username, address) pair or the address has failed too often; the attempt is
    reserved before the password hash is computed)."""
    address = request.client.host if request.client else "unknown"
    attempt = ctx.throttle.begin(body.username, address)
    try:
        user = ctx.accounts.authenticate(body.username, body.password)
    except AuthError:
        attempt.failed()
        raise
    except BaseException:
        attempt.cancel()  # not a wrong password (e.g. storage): release the reservation
        raise
    attempt.succeeded()
    return user


async def _off_loop(ctx: Context, fn: Callable[..., T], *args: Any) -> T:
    """Run fn in the bounded password-hashing pool (not the shared worker threads), so that
    a burst of logins queues there and never in front of session control."""
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(ctx.hash_pool, fn, *args)


def _cookie_login(ctx: Context, body: Credentials, request: Request) -> tuple[User, str, float]:
    user = _authenticate(ctx, body, request)
    token, expires = ctx.accounts.issue_token(user, "cookie")
    return user, token, expires


def _bearer_login(ctx: Context, body: Credentials, request: Request) -> tuple[User, str, float]:
    user = _authenticate(ctx, body, request)
    token, expires = ctx.accounts.issue_token(user, "bearer")
    return user, token, expires


@router.post("/login", response_model=LoginOut)
async def login(body: Credentials, request: Request, response: Response, ctx: FastCtx) -> LoginOut:
    """Check the credentials and set an HttpOnly, SameSite=Lax session cookie."""
    user, token, expires = await _off_loop(ctx, _cookie_login, ctx, body, request)
    response.set_cookie(
        ctx.server.cookie_name,
        token,
        max_age=int(ctx.server.token_ttl_s),
        httponly=True,
        samesite="lax",
        secure=ctx.server.cookie_secure,
        path="/",
    )
    await _off_loop(ctx, ctx.store.audit, user.username, "login", f"user:{user.id}",
                    {"via": "cookie"})  # fmt: skip
    return LoginOut(user=UserOut(**user.to_dict()), expires_at_s=expires)


@router.post("/token", response_model=TokenOut)
async def token(body: Credentials, request: Request, ctx: FastCtx) -> TokenOut:
    """Check the credentials and return a bearer token for REST clients."""
    user, tok, expires = await _off_loop(ctx, _bearer_login, ctx, body, request)
    await _off_loop(ctx, ctx.store.audit, user.username, "login", f"user:{user.id}",
                    {"via": "bearer"})  # fmt: skip
    return TokenOut(token=tok, expires_at_s=expires, user=UserOut(**user.to_dict()))


@router.post("/logout", status_code=204)
def logout(request: Request, response: Response, user: CurrentUser, ctx: Ctx) -> Response:
    """Revoke the token of this request and clear the cookie."""
    tok = request_token(request, ctx.server.cookie_name)
    if tok:
        ctx.accounts.revoke_token(tok)
    response = Response(status_code=204)
    response.delete_cookie(ctx.server.cookie_name, path="/")
    ctx.store.audit(user.username, "logout", f"user:{user.id}", {})
    return response


@router.get("/me", response_model=UserOut)
def me(user: CurrentUser) -> UserOut:
    """The logged-in user."""
    return UserOut(**user.to_dict())
