"""The one kneetune CLI: every subcommand, under every alias, explains every argument."""

from __future__ import annotations

import argparse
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
