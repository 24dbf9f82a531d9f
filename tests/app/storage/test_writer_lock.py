"""One writer per database: a second writer (in this process or another) refuses to start,
naming the PID of the holder; the lock goes with the holder."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from app.storage.lock import DatabaseLockedError
from app.storage.store import Store
from tests.serving import free_port
from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[3]


def test_a_second_writer_store_is_refused_until_the_first_closes(tmp_path: Path) -> None:
    first = Store(tmp_path / "k.db", writer=True)
    with pytest.raises(DatabaseLockedError, match=f"PID {os.getpid()}"):
        Store(tmp_path / "k.db", writer=True)
    reader = Store(tmp_path / "k.db")  # readers take no lock
    reader.close()
    first.close()
    again = Store(tmp_path / "k.db", writer=True)  # released by close()
    again.close()


def _env(data_dir: Path) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "KNEETUNE_DATA_DIR": str(data_dir),
        "KNEETUNE_VIEWER_ENABLED": "false",
    }


def test_two_processes_on_one_data_dir_the_second_refuses(tmp_path: Path) -> None:
    port = free_port()
    log = open(tmp_path / "first.log", "wb")
    first = subprocess.Popen(
        [sys.executable, "-m", "server", "serve", "--port", str(port), "--no-viewer"],
        cwd=ROOT, env=_env(tmp_path), stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:

        def healthy() -> bool:
            assert first.poll() is None, (tmp_path / "first.log").read_text()  # it died
            try:
                return httpx.get(f"http://127.0.0.1:{port}/api/health").status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(healthy, 60, interval_s=0.1, what="the first server's /api/health")
        second = subprocess.run(
            [sys.executable, "-m", "server", "serve", "--port", str(free_port()), "--no-viewer"],
            cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert second.returncode == 2, second.stdout + second.stderr
        assert f"PID {first.pid}" in second.stderr and "in use" in second.stderr
        demo = subprocess.run(
            [sys.executable, "-m", "app", "demo", "--quiet", "--max-updates", "1"],
            cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert demo.returncode == 2 and f"PID {first.pid}" in demo.stderr, demo.stderr
        assert httpx.get(f"http://127.0.0.1:{port}/api/health").status_code == 200
    finally:
        first.terminate()
        first.wait(30)
        log.close()
