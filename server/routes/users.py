"""User accounts (admin only)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path

from server.checked_rows import valid_rows
from server.deps import AdminUser, Ctx
from server.problems import ApiError
from server.schemas import PROBLEMS, UserIn, UserOut, UserPatch

router = APIRouter(prefix="/api/users", tags=["users"], responses=PROBLEMS)


@router.get("", response_model=list[UserOut])
def list_users(admin: AdminUser, ctx: Ctx) -> list[UserOut]:
    users = valid_rows(UserOut, (u.to_dict() for u in ctx.accounts.list_users()), "user")
    return [UserOut(**u) for u in users]


@router.post("", response_model=UserOut, status_code=201)
def create_user(body: UserIn, admin: AdminUser, ctx: Ctx) -> UserOut:
    u = ctx.accounts.create_user(body.username, body.password, body.role, body.display_name)
    ctx.store.audit(
        admin.username, "user_create", f"user:{u.id}", {"username": u.username, "role": u.role}
    )
    return UserOut(**u.to_dict())


UserId = Annotated[int, Path(ge=1, le=2**53 - 1, description="the user's id")]


@router.patch("/{user_id}", response_model=UserOut)
def update_user(user_id: UserId, body: UserPatch, admin: AdminUser, ctx: Ctx) -> UserOut:
    """Change an account. An admin cannot re-password, demote or deactivate their own account
    here, nor demote or deactivate the last active admin (409), so that nobody locks
    themselves or the last admin out by mistake."""
    if user_id == admin.id and body.password is not None:
        raise ApiError(
            409,
            "own_account",
            "you cannot change the password of your own account here",
            field="user_id",
            fix="ask another admin, or use `kneetune create-admin` on the server",
        )
    u = ctx.accounts.update_user(
        user_id,
        role=body.role,
        password=body.password,
        display_name=body.display_name,
        active=body.active,
        actor_id=admin.id,
    )
    changed = sorted(k for k, v in body.model_dump().items() if v is not None)
    ctx.store.audit(admin.username, "user_update", f"user:{u.id}", {"changed": changed})
    return UserOut(**u.to_dict())
