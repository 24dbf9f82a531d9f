"""Auth: anonymous requests get 401 on every data route, roles are enforced, cookies are
HttpOnly + SameSite=Lax, bearer tokens work and can be revoked, the first admin is made once."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.accounts import Accounts
from app.storage.store import Store
from server.cli import main as cli_main
from server.main import PUBLIC_PATHS
from tests.server.conftest import ADMIN, CLINICIAN, assert_problem


def _api_routes(app: FastAPI) -> list[tuple[str, str]]:
    """Every (method, path) of the OpenAPI schema under /api except the public ones."""
    out = []
    for path, ops in app.openapi()["paths"].items():
        if path.startswith("/api") and path not in PUBLIC_PATHS:
            concrete = re.sub(r"\{[^}]+\}", "1", path)
            out += [(m.upper(), concrete) for m in sorted(ops)]
    return out


def test_every_data_route_refuses_anonymous(app: FastAPI, anon: TestClient) -> None:
    routes = _api_routes(app)
    assert len(routes) >= 25  # the whole API, not a sample
    for method, path in routes:
        r = anon.request(method, path, json={})
        body = assert_problem(r, 401)
        assert body["code"] == "not_authenticated", (method, path)
        assert r.headers.get("www-authenticate") == "Bearer"


def test_a_wrong_token_is_anonymous(anon: TestClient) -> None:
    r = anon.get("/api/patients", headers={"Authorization": "Bearer not-a-token"})
    assert_problem(r, 401)
    anon.cookies.set("kneetune_session", "forged")
    assert_problem(anon.get("/api/patients"), 401)


def test_stream_refuses_anonymous(anon: TestClient) -> None:
    with anon.websocket_connect("/api/sessions/x/stream") as ws:
        with pytest.raises(WebSocketDisconnect) as e:
            ws.receive_bytes()
    assert e.value.code == 4401


def test_login_sets_httponly_samesite_cookie(anon: TestClient) -> None:
    r = anon.post("/api/auth/login", json={"username": CLINICIAN[0], "password": CLINICIAN[1]})
    assert r.status_code == 200
    cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=lax" in cookie and "Path=/" in cookie
    assert "token" not in r.json()  # the browser never sees the token in JS
    assert anon.get("/api/auth/me").json()["username"] == CLINICIAN[0]
    assert anon.post("/api/auth/logout").status_code == 204
    assert_problem(anon.get("/api/auth/me"), 401)


def test_wrong_password_and_unknown_user_look_the_same(anon: TestClient) -> None:
    a = assert_problem(
        anon.post("/api/auth/login", json={"username": "clin", "password": "x"}), 401
    )
    b = assert_problem(
        anon.post("/api/auth/login", json={"username": "nobody", "password": "x"}), 401
    )
    assert a["detail"] == b["detail"]


def test_bearer_token_for_rest_clients(app: FastAPI) -> None:
    c = TestClient(app)
    r = c.post("/api/auth/token", json={"username": ADMIN[0], "password": ADMIN[1]})
    assert r.status_code == 200
    token = r.json()["token"]
    assert "set-cookie" not in r.headers
    h = {"Authorization": f"Bearer {token}"}
    assert c.get("/api/patients", headers=h).status_code == 200
    assert c.post("/api/auth/logout", headers=h).status_code == 204
    assert_problem(c.get("/api/patients", headers=h), 401)


def test_roles(clinician: TestClient, admin: TestClient) -> None:
    body = assert_problem(clinician.get("/api/users"), 403)
    assert body["code"] == "forbidden"
    new = {"username": "clin2", "password": "another-password", "role": "clinician"}
    assert_problem(clinician.post("/api/users", json=new), 403)
    assert admin.get("/api/users").status_code == 200
    assert admin.post("/api/users", json=new).status_code == 201
    assert_problem(admin.post("/api/users", json=new), 409)
    p = clinician.post("/api/patients", json={"name": "P"}).json()
    assert_problem(clinician.delete(f"/api/patients/{p['id']}"), 403)
    assert admin.delete(f"/api/patients/{p['id']}").status_code == 204


def test_deactivated_user_loses_access(
    app: FastAPI, admin: TestClient, clinician: TestClient
) -> None:
    uid = next(u["id"] for u in admin.get("/api/users").json() if u["username"] == CLINICIAN[0])
    assert clinician.get("/api/patients").status_code == 200
    assert admin.patch(f"/api/users/{uid}", json={"active": False}).status_code == 200
    assert_problem(clinician.get("/api/patients"), 401)


def test_passwords_are_argon2_and_tokens_hashed(app: FastAPI, clinician: TestClient) -> None:
    db = app.state.ctx.store.connection()
    hashes = [r[0] for r in db.execute("SELECT password_hash FROM users")]
    assert hashes and all(h.startswith("$argon2id$") for h in hashes)
    cookie = clinician.cookies.get("kneetune_session")
    stored = [r[0] for r in db.execute("SELECT token_sha256 FROM auth_tokens")]
    assert cookie and cookie not in stored and len(stored[0]) == 64


def test_first_run_admin_once_and_create_admin(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    store = Store(tmp_path / "k.db")
    acc = Accounts(store)
    pw = acc.ensure_admin()
    assert pw and acc.authenticate("admin", pw).is_admin
    assert acc.ensure_admin() is None  # printed once only
    store.close()
    monkeypatch.setenv("KNEETUNE_DB_PATH", str(tmp_path / "k.db"))
    monkeypatch.setenv("NEW_ADMIN_PW", "a-brand-new-password")
    from app.settings import get_settings

    get_settings.cache_clear()
    try:
        assert cli_main(["create-admin", "--password-env", "NEW_ADMIN_PW"]) == 0
    finally:
        get_settings.cache_clear()
    assert "ready" in capsys.readouterr().out
    store = Store(tmp_path / "k.db")
    assert Accounts(store).authenticate("admin", "a-brand-new-password").is_admin
    store.close()


def test_repeated_wrong_passwords_are_throttled(anon: TestClient) -> None:
    bad = {"username": CLINICIAN[0], "password": "wrong-password"}
    for _ in range(5):
        assert_problem(anon.post("/api/auth/login", json=bad), 401)
    good = {"username": CLINICIAN[0], "password": CLINICIAN[1]}
    body = assert_problem(anon.post("/api/auth/token", json=good), 429)
    assert body["code"] == "too_many_attempts" and "wait" in body["fix"]
    assert anon.post(
        "/api/auth/login", json={"username": ADMIN[0], "password": ADMIN[1]}
    ).is_success


def test_cookie_requests_from_another_site_are_refused(clinician: TestClient) -> None:
    evil = {"Origin": "http://evil.example"}
    body = assert_problem(clinician.post("/api/patients", json={"name": "X"}, headers=evil), 403)
    assert body["code"] == "foreign_origin"
    assert clinician.get("/api/patients").json() == []
    same = {"Origin": "http://testserver"}
    assert clinician.post("/api/patients", json={"name": "X"}, headers=same).status_code == 201
