"""The one kneetune CLI: every subcommand, under every alias, explains every argument."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from server.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
EXPECTED = {
    "serve",
    "create-admin",
    "demo",
    "export",
    "import",
    "record",
    "pretrain",
    "device-emulator",
    "cohort",
}


def _subcommands(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = (a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_subcommand_is_registered() -> None:
    assert set(_subcommands(build_parser())) >= EXPECTED


def test_every_argument_of_every_subcommand_has_help() -> None:
    missing = [
        f"{name} {a.dest}"
        for name, sp in _subcommands(build_parser()).items()
        for a in sp._actions
        if not isinstance(a, argparse._HelpAction) and not (a.help or "").strip()
    ]
    assert not missing, f"arguments without --help text: {missing}"


def test_python_m_app_and_server_are_the_same_cli() -> None:
    outs = [
        subprocess.run(
            [sys.executable, "-m", mod, "--help"], cwd=ROOT, capture_output=True, text=True
        )
        for mod in ("app", "server")
    ]
    assert [o.returncode for o in outs] == [0, 0], [o.stderr for o in outs]
    assert outs[0].stdout == outs[1].stdout
    for name in EXPECTED:
        assert name in outs[0].stdout


def test_cohort_without_the_research_harness_is_one_clear_line(tmp_path: Path) -> None:
    """The image ships the product layers only (Dockerfile: no benchmarks/): there `kneetune
    cohort` exits 2 with one line naming what is missing, not a traceback."""
    for layer in ("app", "server", "sim", "tuner", "plant", "migrations", "static"):
        (tmp_path / layer).symlink_to(ROOT / layer)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # an editable install puts a checkout (with benchmarks/) on sys.path: take it off
    run = (
        "import os, runpy, sys; "
        "sys.path = [p for p in sys.path if not os.path.isdir(os.path.join(p, 'benchmarks'))]; "
        "sys.argv = ['kneetune', 'cohort', '--patients', '1']; "
        "runpy.run_module('server', run_name='__main__')"
    )
    out = subprocess.run(
        [sys.executable, "-c", run],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert "benchmarks/research" in out.stderr and out.stdout == ""


def test_cohort_help_is_the_research_runners() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "app", "cohort", "--help"], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "--initial-impedance" in out.stdout and "--patients" in out.stdout
