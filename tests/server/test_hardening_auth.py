"""Authentication hardening: the login throttle, streams outliving their credentials, common
passwords and the security headers, each attack reproduced against the real app."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import httpx
import pytest
from argon2 import PasswordHasher
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.accounts import Accounts, common_passwords, validate_password
from app.errors import InvalidInputError
from server.hardening.throttle import LoginThrottle
from server.problems import ApiError
from tests.fakes import FakePlant
from tests.server.conftest import ADMIN, CLINICIAN, assert_problem, login, make_app
from tests.serving import serve_in_thread

# -- the login throttle ---------------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_concurrent_wrong_passwords_are_all_counted_before_any_is_checked(
    tmp_path: Path,
) -> None:
    """40 concurrent wrong passwords against a limit of 5: at most 5 reach the hash."""
    app = make_app(tmp_path)
    # a hash that takes tens of ms, so that the 40 requests really overlap
    app.state.ctx.accounts._hasher = PasswordHasher(time_cost=4, memory_cost=8192, parallelism=1)
    statuses: list[int] = []
    barrier = threading.Barrier(40)
    with serve_in_thread(app) as base:

        def attempt() -> None:
            with httpx.Client(base_url=base, timeout=60) as c:
                barrier.wait()
                bad = {"username": CLINICIAN[0], "password": "wrong-password"}
                statuses.append(c.post("/api/auth/token", json=bad).status_code)

        threads = [threading.Thread(target=attempt) for _ in range(40)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
    app.state.ctx.store.close()
    assert len(statuses) == 40
    assert statuses.count(401) <= 5 and statuses.count(401) + statuses.count(429) == 40


def test_an_attacker_elsewhere_does_not_lock_the_real_user_out(app: FastAPI) -> None:
    attacker = TestClient(app, client=("10.0.0.66", 50000))
    bad = {"username": ADMIN[0], "password": "wrong-password"}
    for _ in range(5):
        assert_problem(attacker.post("/api/auth/token", json=bad), 401)
    r = attacker.post("/api/auth/token", json=bad)
    assert_problem(r, 429)
    assert int(r.headers["retry-after"]) >= 1
    real = TestClient(app, client=("10.0.0.1", 50000))
    r = real.post("/api/auth/token", json={"username": ADMIN[0], "password": ADMIN[1]})
    assert r.status_code == 200, r.text  # not delayed at all from the admin's own machine


def test_spraying_usernames_from_one_address_is_limited(app: FastAPI) -> None:
    sprayer = TestClient(app, client=("10.0.0.77", 50000))
    for i in range(20):
        bad = {"username": f"user{i}", "password": "wrong-password"}
        assert_problem(sprayer.post("/api/auth/token", json=bad), 401)
    body = assert_problem(
        sprayer.post("/api/auth/token", json={"username": "user99", "password": "x" * 10}), 429
    )
    assert "address" in body["detail"]
    other = TestClient(app, client=("10.0.0.78", 50000))
    good = {"username": ADMIN[0], "password": ADMIN[1]}
    assert other.post("/api/auth/token", json=good).is_success


def _try(t: LoginThrottle, ok: bool, user: str = "admin", addr: str = "a") -> None:
    attempt = t.begin(user, addr)
    attempt.succeeded() if ok else attempt.failed()


def test_the_throttle_slows_down_with_doubling_delays_and_never_locks() -> None:
    clock = Clock()
    t = LoginThrottle(max_failures=3, base_delay_s=2.0, max_delay_s=16.0, clock=clock)
    for _ in range(3):
        _try(t, False)
    with pytest.raises(ApiError) as e:
        t.begin("admin", "a")
    assert e.value.status == 429 and e.value.headers == {"Retry-After": "2"}
    delays = []
    for _ in range(5):  # each further failure doubles the wait, up to the cap
        wait = int((e.value.headers or {})["Retry-After"])
        delays.append(wait)
        clock.t += wait
        _try(t, False)
        with pytest.raises(ApiError) as e:
            t.begin("admin", "a")
    assert delays == [2, 4, 8, 16, 16]
    clock.t += 16
    _try(t, True)  # the right password still works once the delay is over
    for _ in range(2):
        _try(t, False)  # and it cleared the failures
    t.begin("admin", "a").cancel()


def test_attempts_in_flight_count_against_the_limit() -> None:
    t = LoginThrottle(max_failures=2, clock=Clock())
    a, b = t.begin("u", "x"), t.begin("u", "x")
    with pytest.raises(ApiError):
        t.begin("u", "x")  # two already in flight
    a.failed()
    b.cancel()  # released without counting
    t.begin("u", "x").failed()
    with pytest.raises(ApiError):
        t.begin("u", "x")


# -- streams of revoked credentials ----------------------------------------------------------


def _factory(spec: Any, patient: dict[str, Any], mode: str, seed: int, sid: str) -> FakePlant:
    return FakePlant(seed=seed, delay_s=0.03)


@pytest.fixture
def sapp(tmp_path: Path) -> Any:
    a = make_app(tmp_path, plant_factory=_factory)
    yield a
    a.state.ctx.manager.shutdown()
    a.state.ctx.store.close()


def _running(client: TestClient) -> str:
    pid = client.post("/api/patients", json={"name": "Ann"}).json()["id"]
    sid = client.post("/api/sessions", json={"patient_id": pid, "max_updates": 500}).json()["id"]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    return str(sid)


def _closed_with(ws: Any) -> int:
    """Read until the server closes; the close code."""
    with pytest.raises(WebSocketDisconnect) as closed:
        for _ in range(100_000):
            ws.receive_bytes()
    return int(closed.value.code)


@pytest.mark.parametrize("how", ["logout", "deactivate", "password"])
def test_streams_of_revoked_credentials_close_with_4401(sapp: FastAPI, how: str) -> None:
    client = login(TestClient(sapp), CLINICIAN)
    admin = login(TestClient(sapp), ADMIN)
    sid = _running(client)
    with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.receive_bytes()  # streaming
        uid = client.get("/api/auth/me").json()["id"]
        if how == "logout":
            assert client.post("/api/auth/logout").status_code == 204
        elif how == "deactivate":
            assert admin.patch(f"/api/users/{uid}", json={"active": False}).is_success
        else:
            r = admin.patch(f"/api/users/{uid}", json={"password": "a-whole-new-secret-9"})
            assert r.is_success
        assert _closed_with(ws) == 4401
    assert len(sapp.state.ctx.streams) == 0
    client.cookies.clear()
    client.post(f"/api/sessions/{sid}/stop")


def test_other_users_streams_survive_a_revocation(sapp: FastAPI) -> None:
    client = login(TestClient(sapp), CLINICIAN)
    admin = login(TestClient(sapp), ADMIN)
    sid = _running(client)
    with admin.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.receive_bytes()
        assert client.post("/api/auth/logout").status_code == 204
        for _ in range(5):
            ws.receive_bytes()  # still streaming
    admin.post(f"/api/sessions/{sid}/stop")


# -- the Origin check follows the token's source ----------------------------------------------


@pytest.mark.parametrize("auth", ["Basic Y2xpbjp4", "Token abc", "Bearer"])
def test_a_cookie_request_with_another_authorization_scheme_is_origin_checked(
    clinician: TestClient, auth: str
) -> None:
    """Only a Bearer header replaces the cookie; with any other scheme the cookie
    authenticates, so a foreign Origin is refused as for any cookie request."""
    evil = {"Origin": "http://evil.example", "Authorization": auth}
    r = clinician.post("/api/patients", json={"name": "X"}, headers=evil)
    body = assert_problem(r, 403)
    assert body["code"] == "foreign_origin" and "bearer token" in str(body["fix"])
    assert clinician.get("/api/patients").json() == []


def test_a_bearer_request_from_another_origin_is_a_rest_client(clinician: TestClient) -> None:
    tok = clinician.post(
        "/api/auth/token", json={"username": CLINICIAN[0], "password": CLINICIAN[1]}
    ).json()["token"]
    evil = {"Origin": "http://evil.example", "Authorization": f"Bearer {tok}"}
    assert clinician.post("/api/patients", json={"name": "X"}, headers=evil).status_code == 201
    # a bearer header that names no valid token never falls back to the cookie
    bad = {"Origin": "http://evil.example", "Authorization": "Bearer not-a-token"}
    assert_problem(clinician.post("/api/patients", json={"name": "Y"}, headers=bad), 401)
    assert [p["name"] for p in clinician.get("/api/patients").json()] == ["X"]


# -- passwords -------------------------------------------------------------------------------


@pytest.mark.parametrize("pw", ["1234567890", "qwertyuiop", "Password123", "0000000000"])
def test_common_passwords_are_refused(admin: TestClient, pw: str) -> None:
    with pytest.raises(InvalidInputError):
        validate_password(pw)
    body = assert_problem(
        admin.post("/api/users", json={"username": "newbie", "password": pw}), 422
    )
    assert "password" in str(body["field"])
    assert "newbie" not in {u["username"] for u in admin.get("/api/users").json()}


def test_the_common_password_list_is_shipped_with_its_source() -> None:
    from app.accounts import COMMON_PASSWORDS_FILE

    head = COMMON_PASSWORDS_FILE.read_text().splitlines()[:5]
    assert any("zxcvbn" in line for line in head)
    assert len(common_passwords()) > 1000 and "1234567890" in common_passwords()
    assert validate_password("correct horse battery staple") == "correct horse battery staple"


def test_setting_a_common_password_on_an_account_is_refused(tmp_path: Path) -> None:
    from app.storage.store import Store

    store = Store(tmp_path / "k.db")
    acc = Accounts(store, hasher=PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1))
    u = acc.create_user("ann", "ann-has-a-good-secret")
    with pytest.raises(InvalidInputError):
        acc.update_user(u.id, password="iloveyou12")
    assert acc.authenticate("ann", "ann-has-a-good-secret").id == u.id
    store.close()


# -- security headers --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path", ["/", "/docs", "/openapi.json", "/api/health", "/static/app.css", "/api/nothing"]
)
def test_every_page_sends_the_security_headers(anon: TestClient, path: str) -> None:
    r = anon.get(path)
    csp = r.headers["content-security-policy"]
    assert "frame-ancestors 'none'" in csp and "script-src 'self'" in csp
    assert "object-src 'none'" in csp and "'unsafe-eval'" not in csp
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["referrer-policy"] == "no-referrer"
    assert r.headers["x-content-type-options"] == "nosniff"


def test_docs_inline_script_is_allowed_by_its_hash_only(anon: TestClient) -> None:
    import base64
    import hashlib
    import re

    r = anon.get("/docs")
    script = re.search(r"<script>(.*?)</script>", r.text, flags=re.S)
    assert script is not None
    digest = base64.b64encode(hashlib.sha256(script.group(1).encode()).digest()).decode()
    assert f"'sha256-{digest}'" in r.headers["content-security-policy"]
    script_src = r.headers["content-security-policy"].split("script-src ")[1].split(";")[0]
    assert "'unsafe-inline'" not in script_src


def test_the_viewer_origin_may_be_framed_while_it_runs(tmp_path: Path) -> None:
    from tests.serving import free_port

    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    with TestClient(app) as c:
        csp = c.get("/").headers["content-security-policy"]
        assert f"frame-src {app.state.ctx.viewer.origin}" in csp
    assert "frame-src 'none'" in TestClient(app).get("/").headers["content-security-policy"]
    app.state.ctx.store.close()
