"""Pre-trained policies (offline PICE, Algorithm 1) a session can start from."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.deps import Ctx, CurrentUser
from server.schemas import PROBLEMS

router = APIRouter(prefix="/api", tags=["policies"], responses=PROBLEMS)


def _summary(p: dict[str, Any]) -> dict[str, Any]:
    data = p.get("data") or {}
    sel = data.get("selection") if isinstance(data, dict) else None
    return {
        "id": p["id"],
        "kind": p["kind"],
        "created_at": p["created_at"],
        "label": (data.get("name") or None) if isinstance(data, dict) else None,
        "selection": sel,
    }


@router.get("/policies")
def list_policies(user: CurrentUser, ctx: Ctx) -> list[dict[str, Any]]:
    """Stored offline (pre-trained) policy sets, oldest first (H matrices left out)."""
    return [_summary(p) for p in ctx.store.list_policies(kind="offline")]
