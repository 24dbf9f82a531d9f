"""Offline pre-training jobs (PICE Algorithm 1 on stored samples), run in the background."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.pretrain import Selection
from server.checked_rows import valid_row
from server.deps import Ctx, CurrentUser
from server.schemas import PROBLEMS, JobOut

router = APIRouter(prefix="/api/pretrain", tags=["policies"], responses=PROBLEMS)


@router.post("", status_code=202, response_model=JobOut)
def submit(selection: Selection, user: CurrentUser, ctx: Ctx) -> dict[str, Any]:
    """Start training per-phase policies from the selected samples; poll the job for the
    resulting policy id (result.policy_id) to start a session from it."""
    job_id = ctx.jobs.submit(selection, user.username)
    return ctx.jobs.get(job_id)


@router.get("/{job_id}", response_model=JobOut)
def get_job(job_id: str, user: CurrentUser, ctx: Ctx) -> JobOut:
    return valid_row(JobOut, ctx.jobs.get(job_id), "job")
