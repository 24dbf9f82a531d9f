"""`kneetune cohort`: the research cohort runner, imported only when the command runs.

The runner (the PICE paper's protocols over a virtual cohort: docs/research/tuning.md) is research,
not product: it lives in benchmarks/research/cohort.py, beside the benchmarks, and the
product image (Dockerfile) ships without it. This module is the one product module that
names it (tests/test_layers.py holds that), by name and only when `kneetune cohort` runs;
where the package is absent the command says so in one line and exits 2.

The subcommand takes its arguments verbatim (its own parser, the runner's, reads them), so
building the kneetune parser imports nothing of the harness; `kneetune cohort --help` prints
the runner's help.
"""

from __future__ import annotations

import argparse
import importlib
import sys

RESEARCH_MODULE = "benchmarks.research.cohort"
"""The module that defines the cohort command (`add_command`, the server.cli convention)."""
MISSING = (
    "error: `kneetune cohort` runs the research harness (benchmarks/research/), which this "
    "installation does not include; run it from a source checkout of kneetune"
)


def add_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # prefix_chars "+": no argument of the runner ("--patients", "--help") is an option of
    # this pass-through parser, so every one reaches `argv` as it was typed
    p = sub.add_parser(
        "cohort",
        help="PICE protocols over a virtual cohort, in parallel (research harness)",
        add_help=False,
        prefix_chars="+",
    )
    p.add_argument(
        "argv",
        nargs="*",
        metavar="ARG",
        help="the cohort runner's arguments (`kneetune cohort --help` lists them)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Import the research harness, parse args.argv with its parser and run it."""
    try:
        research = importlib.import_module(RESEARCH_MODULE)
    except ModuleNotFoundError as e:
        if e.name is None or not RESEARCH_MODULE.startswith(e.name):
            raise  # the harness is there but one of its own imports is not
        print(MISSING, file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog="kneetune")
    research.add_command(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args(["cohort", *args.argv])
    return int(ns.func(ns))
