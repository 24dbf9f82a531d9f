"""schemathesis against the running app, authenticated, with every check (issue 14).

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

from server.background import serve_in_thread
from server.throttle import LoginThrottle
from tests.server.conftest import make_app

pytest.importorskip("schemathesis", reason="schemathesis (test extra) is not installed")

FUZZ_USER, FUZZ_PASSWORD = "fz-owner", "fuzzing-owner-secret-7"
MAX_EXAMPLES = int(os.environ.get("KNEETUNE_FUZZ_EXAMPLES", "25"))
ROOT = Path(__file__).resolve().parents[2]


CONFIG = """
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
