"""Login (cookie for the browser, bearer token for REST clients), logout and who am I."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from app.accounts import User
from app.errors import AuthError
from server.context import Context
from server.deps import Ctx, CurrentUser, request_token
from server.schemas import PROBLEMS, Credentials, LoginOut, TokenOut, UserOut

router = APIRouter(prefix="/api/auth", tags=["auth"], responses=PROBLEMS)


def _authenticate(ctx: Context, body: Credentials, request: Request) -> User:
    """Check credentials under the login throttle (server.throttle: 429 with Retry-After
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


@router.post("/login", response_model=LoginOut)
def login(body: Credentials, request: Request, response: Response, ctx: Ctx) -> LoginOut:
    """Check the credentials and set an HttpOnly, SameSite=Lax session cookie."""
    user = _authenticate(ctx, body, request)
    token, expires = ctx.accounts.issue_token(user, "cookie")
    response.set_cookie(
        ctx.server.cookie_name,
        token,
        max_age=int(ctx.server.token_ttl_s),
        httponly=True,
        samesite="lax",
        secure=ctx.server.cookie_secure,
        path="/",
    )
    ctx.store.audit(user.username, "login", f"user:{user.id}", {"via": "cookie"})
    return LoginOut(user=UserOut(**user.to_dict()), expires_at_s=expires)


@router.post("/token", response_model=TokenOut)
def token(body: Credentials, request: Request, ctx: Ctx) -> TokenOut:
    """Check the credentials and return a bearer token for REST clients."""
    user = _authenticate(ctx, body, request)
    tok, expires = ctx.accounts.issue_token(user, "bearer")
    ctx.store.audit(user.username, "login", f"user:{user.id}", {"via": "bearer"})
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
