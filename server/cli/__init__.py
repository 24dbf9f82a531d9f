"""The one `kneetune` command line: every subcommand of every layer.

`kneetune ...`, `python -m server ...` and `python -m app ...` are the same CLI. Each command
lives in its own module listed in COMMANDS; the module defines `add_command(subparsers)`,
which registers a subparser with `set_defaults(func=handler)`, where handler(args) -> int is
the exit code. Modules are imported only to build the parser, so a command's heavy imports
(MuJoCo, the web server) load only when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMANDS: tuple[str, ...] = (
    "server.cli.serve",  # kneetune serve
    "server.cli.admin",  # kneetune create-admin
    "app.demo",  # kneetune demo
    "app.data_commands",  # kneetune export / import / record / pretrain
    "app.device.cli",  # kneetune device-emulator
    "server.cmd_cohort",  # kneetune cohort (research harness: benchmarks/research)
)


def build_parser(modules: Sequence[str] = COMMANDS) -> argparse.ArgumentParser:
    """The argument parser with one subcommand per registered command."""
    p = argparse.ArgumentParser(
        prog="kneetune",
        description="kneetune: reinforcement-learning (PICE) impedance tuning of a powered knee",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in modules:
        importlib.import_module(name).add_command(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse argv (default sys.argv) and run the chosen command; returns the exit code. An
    application error (a refused database, bad input) is printed as one line naming the
    problem and its fix, exit code 2, never a traceback."""
    from app.errors import KneetuneError

    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args))
    except KneetuneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
