"""schemathesis against the running app, authenticated, with every check.

The server is the real app on uvicorn (127.0.0.1, a temporary database) with the real sim
plants; a started session walks at its spec's pace (real time by default), so it stays live
for approve, reject, override and approve-mode (reached through the OpenAPI links of
server/openapi.py). The run's summary is printed; the
test fails on any failure schemathesis reports.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from server.hardening.throttle import LoginThrottle
from tests.server.conftest import make_app
from tests.serving import serve_in_thread
from tests.waiting import wait_for

pytest.importorskip("schemathesis", reason="schemathesis (test extra) is not installed")

FUZZ_USER, FUZZ_PASSWORD = "fz-owner", "fuzzing-owner-secret-7"
MAX_EXAMPLES = int(os.environ.get("KNEETUNE_FUZZ_EXAMPLES", "25"))
ROOT = Path(__file__).resolve().parents[2]


CONFIG = """
[checks]
# response times are measured by benchmarks (make bench), never asserted by a test: the
# check's 10 s default fails on a loaded machine; this limit only catches a hung request
max_response_time = 120.0

[phases.stateful]
max-steps = 20
"""


@pytest.mark.slow
def test_schemathesis_finds_no_failure_with_all_checks(tmp_path: Path) -> None:
    app = make_app(tmp_path / "data")  # the real plants: sim sessions at the spec's pace
    config = tmp_path / "schemathesis.toml"
    config.write_text(CONFIG)
    ctx = app.state.ctx
    ctx.accounts.create_user(FUZZ_USER, FUZZ_PASSWORD, role="admin")
    # the fuzzer's own wrong logins come from the same address as its real ones
    ctx.throttle = LoginThrottle(max_failures_per_address=10**9)
    try:
        with serve_in_thread(app) as base:
            env = {
                **os.environ,
                "PYTHONPATH": os.pathsep.join([str(ROOT), *sys.path]),
                "SCHEMATHESIS_HOOKS": "tests.server.fuzz_hooks",
                "KNEETUNE_FUZZ_BASE": base,
                "KNEETUNE_FUZZ_USER": FUZZ_USER,
                "KNEETUNE_FUZZ_PASSWORD": FUZZ_PASSWORD,
            }
            cmd = [
                sys.executable, "-m", "schemathesis.cli", "--no-color", "--config-file",
                str(config), "run", f"{base}/openapi.json",
                "--checks", "all", "--max-examples", str(MAX_EXAMPLES), "--workers", "1",
                "--seed", "14", "--suppress-health-check", "all", "--request-timeout", "90",
                "--generation-database", "none",
            ]  # fmt: skip
            r = subprocess.run(
                cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=3000,
                stdin=subprocess.DEVNULL,
            )  # fmt: skip
    finally:
        ctx.manager.shutdown()
        ctx.store.close()
    print(r.stdout[-6000:])
    assert r.returncode == 0, r.stdout[-20000:] + r.stderr[-3000:]


def test_every_session_operation_passes_every_check_on_a_live_session(tmp_path: Path) -> None:
    """Explicit cases for the state-changing routes a random walk reaches rarely: a live
    approve-mode sim session, and each operation on it validated by schemathesis with all
    of its checks (status, content type, headers, schema of the response)."""

    import schemathesis
    from fastapi.testclient import TestClient
    from schemathesis.checks import CHECKS

    from tests.server.conftest import CLINICIAN

    app = make_app(tmp_path / "data")
    ctx = app.state.ctx
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    checks = [c for c in CHECKS.get_all() if c.__name__ != "ignored_auth"]  # per case below
    try:
        c = TestClient(app)
        tok = c.post("/api/auth/token", json=dict(zip(("username", "password"), CLINICIAN,
                                                      strict=True))).json()["token"]  # fmt: skip
        auth = {"Authorization": f"Bearer {tok}"}
        pid = c.post("/api/patients", json={"name": "Fz"}, headers=auth).json()["id"]
        spec = {"patient_id": pid, "approve_mode": True,
                "plant": {"kind": "sim", "preset": "default", "pace": 8.0}}  # fmt: skip
        sid = c.post("/api/sessions", json=spec, headers=auth).json()["id"]

        def call(path: str, method: str, **kw: object) -> int:
            op = schema[path][method]
            params = {"session_id": sid} if "{session_id}" in path else {}
            if "{name}" in path:
                params = {"name": "adult_natural"}
            case = op.Case(path_parameters=params, headers=auth, **kw)  # type: ignore[arg-type]
            return int(case.call_and_validate(checks=checks).status_code)

        base = "/api/sessions/{session_id}"
        assert call(f"{base}/start", "POST") == 200

        def proposal() -> object:
            return ctx.manager.get(sid)["proposed"]

        wait_for(proposal, 120, interval_s=0.05, what="a proposal")
        assert call(f"{base}/approve", "POST") == 200
        wait_for(proposal, 120, interval_s=0.05, what="the next proposal")
        assert call(f"{base}/reject", "POST") == 200
        assert call(f"{base}/approve-mode", "PUT", body={"on": False}) == 200
        from sim.params import START_PARAMS

        assert call(f"{base}/override", "PUT", body={"params": START_PARAMS.to_mapping()}) == 200
        assert call(f"{base}/pause", "POST") == 200
        assert call(f"{base}/resume", "POST") == 200
        # stopped at once: a session left walking free can reach its target (and end)
        # during the reads below on a loaded machine
        assert call(f"{base}/estop", "POST") == 200
        for sub in ("", "/updates", "/events", "/audit", "/viewer", "/export.json"):
            assert call(f"{base}{sub}", "GET") == 200
        assert call("/api/normative/{name}", "GET") == 200
        assert call(f"{base}/stop", "POST") == 200  # a plain stop of an estopped knee: kept latched
    finally:
        ctx.manager.shutdown()
        ctx.store.close()
