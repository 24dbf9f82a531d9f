"""Shared builders for the server tests: a real app on a temporary SQLite file, users, clients."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from argon2 import PasswordHasher
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.accounts import Accounts
from app.settings import Settings
from server.config import ServerSettings
from server.main import create_app

collect_ignore = ["fuzz_hooks.py"]  # schemathesis hooks, loaded by the fuzz run only

FAST_HASHER = PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
"""Still argon2id, with cheap parameters so that each test's logins take milliseconds."""
ADMIN = ("admin", "admin-password-1")
CLINICIAN = ("clin", "clinician-password-1")


def make_app(
    tmp_path: Path, plant_factory: Any = None, plant_bounds: Any = None, **server: Any
) -> FastAPI:
    settings = Settings(data_dir=tmp_path, db_path=tmp_path / "kneetune.db")
    app = create_app(
        settings,
        ServerSettings(**{"viewer_enabled": False, **server}),
        plant_factory=plant_factory,
        plant_bounds=plant_bounds,
    )
    accounts = Accounts(app.state.ctx.store, hasher=FAST_HASHER)
    app.state.ctx.accounts = accounts
    accounts.create_user(*ADMIN, role="admin")
    accounts.create_user(*CLINICIAN, role="clinician")
    return app


@pytest.fixture
def app(tmp_path: Path) -> Iterator[FastAPI]:
    """The real app; its clients below share it without entering the lifespan, and the
    session manager and store are shut down here."""
    a = make_app(tmp_path)
    yield a
    a.state.ctx.manager.shutdown()
    a.state.ctx.store.close()


@pytest.fixture
def anon(app: FastAPI) -> TestClient:
    return TestClient(app)


def login(client: TestClient, who: tuple[str, str]) -> TestClient:
    r = client.post("/api/auth/login", json={"username": who[0], "password": who[1]})
    assert r.status_code == 200, r.text
    return client


@pytest.fixture
def clinician(app: FastAPI) -> TestClient:
    return login(TestClient(app), CLINICIAN)


@pytest.fixture
def admin(app: FastAPI) -> TestClient:
    return login(TestClient(app), ADMIN)


def assert_problem(r: object, status: int) -> dict[str, object]:
    """The response has the given status and the API's one problem shape."""
    resp = r  # httpx.Response
    assert resp.status_code == status, resp.text  # type: ignore[attr-defined]
    assert resp.headers["content-type"].startswith("application/problem+json")  # type: ignore[attr-defined]
    body = resp.json()  # type: ignore[attr-defined]
    assert set(body) >= {"type", "title", "status", "detail", "code", "field", "fix", "errors"}
    assert body["status"] == status
    assert body["detail"]
    return body
