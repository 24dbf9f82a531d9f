"""kneetune command line (`python -m app`): application commands.

Each command lives in its own module listed in COMMANDS; the module defines
`add_command(subparsers)` which registers a subparser with `set_defaults(func=handler)`,
where handler(args) -> int is the exit code. server/cli.py extends this list with the
commands of the server layer (serve, create-admin) for the `kneetune` entry point.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMANDS: tuple[str, ...] = (
    "app.demo",  # kneetune demo
    "app.datacli",  # kneetune export / import / record / pretrain
    "app.device.cli",  # kneetune device-emulator
    "app.cohort",  # kneetune cohort
)


def build_parser(modules: Sequence[str] = COMMANDS) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="kneetune", description="kneetune: PICE knee tuning")
    sub = p.add_subparsers(dest="command", required=True)
    for name in modules:
        importlib.import_module(name).add_command(sub)
    return p


def main(argv: list[str] | None = None, modules: Sequence[str] = COMMANDS) -> int:
    args = build_parser(modules).parse_args(sys.argv[1:] if argv is None else argv)
    return int(args.func(args))
