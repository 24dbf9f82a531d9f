"""The commands the documents tell a reader to run exist, with the options they are given.

Every `python -m MODULE ...` in a code span or code block of README.md and docs/ (the research
reports reproduce each figure by such a command) names a runnable module; a subcommand of the
kneetune CLI (`python -m app`, `python -m server`) or of `python -m sim` is registered and every
`--option` after it is one of its options; a `python -m benchmarks WORD` selects a section; a
`python -m pytest PATH` names a test file of the repository.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import subprocess
import sys
from collections.abc import Iterator
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"`([^`]+)`")
INDENTED = re.compile(r"^(?: {4}|\t)(.*python -m .*)$", re.M)
CD = re.compile(r"\s*cd ([\w./-]+) &&")
COMMAND = re.compile(r"python -m ([\w.]+)((?:[ \t]+[^\s;|&()`]+)*)")
ARGPARSE_MODULES = ("benchmarks.reach_labels",)
"""Modules run as scripts whose --help is argparse's (answering it runs nothing)."""


def _snippets(text: str) -> Iterator[str]:
    text = text.replace("\\\n", " ")
    for block in FENCE.findall(text):
        yield from block.splitlines()
    prose = FENCE.sub("", text)
    for span in INLINE.findall(prose):
        yield span.replace("\n", " ")
    yield from INDENTED.findall(prose)


def _commands() -> list[tuple[str, Path, str, list[str]]]:
    """(where, folder it runs in, module, arguments) of every `python -m` command in the
    documents; a shell comment ends a command, a leading `cd DIR &&` sets its folder."""
    found = []
    for doc in DOCUMENTS:
        for snippet in _snippets(doc.read_text(encoding="utf-8")):
            snippet = snippet.split(" #", 1)[0]
            cd = CD.match(snippet)
            folder = ROOT / cd[1] if cd else ROOT
            for match in COMMAND.finditer(snippet):
                where = doc.relative_to(ROOT).as_posix()
                found.append((where, folder, match[1], match[2].split()))
    return found


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {o for action in parser._actions for o in action.option_strings}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


@cache
def _cli(module: str) -> dict[str, argparse.ArgumentParser]:
    if module == "sim":
        from sim.cli import build_parser as sim_parser

        return _subparsers(sim_parser())
    from server.cli import build_parser

    parsers = _subparsers(build_parser())
    # `cohort` passes its arguments verbatim to the research harness's own parser
    from benchmarks.research import cohort

    research = argparse.ArgumentParser(prog="kneetune")
    cohort.add_command(research.add_subparsers(dest="command", required=True))
    parsers["cohort"] = _subparsers(research)["cohort"]
    return parsers


@cache
def _help_options(module: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-m", module, "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    return set(re.findall(r"(?<![\w-])--[a-z][\w-]*", out))


def _flags(args: list[str]) -> list[str]:
    return [a.split("=", 1)[0] for a in args if a.startswith("--")]


def _problem(folder: Path, module: str, args: list[str]) -> str | None:
    top = module.split(".")[0]
    if top == "osl_agent":  # the OSL agent's own program, in its own venv
        sub = "__main__" if module == top else module.split(".", 1)[1].replace(".", "/")
        path = ROOT / "agents" / "osl" / "osl_agent" / f"{sub}.py"
        return None if path.is_file() else f"no {path.relative_to(ROOT)}"
    if top == "pytest":
        paths = [a.split("::")[0] for a in args if a.startswith("tests/")]
        missing = [p for p in paths if not (folder / p).exists()]
        return f"no test file {missing}" if missing else None
    if importlib.util.find_spec(module) is None:
        return "no such module"
    if module in ("app", "server", "sim"):
        words = [a for a in args if re.fullmatch(r"[a-z][a-z-]*", a)]
        if not words:
            return None
        parsers = _cli(module)
        if words[0] not in parsers:
            return f"no subcommand {words[0]!r}"
        unknown = set(_flags(args)) - _options(parsers[words[0]])
        return f"unknown options {sorted(unknown)}" if unknown else None
    if module == "benchmarks":
        sections = [p.stem for p in (ROOT / "benchmarks").glob("bench_*.py")]
        words = [
            a
            for i, a in enumerate(args)
            if re.fullmatch(r"[a-z_]+", a) and not (i and args[i - 1] == "--labels")
        ]
        unmatched = [w for w in words if not any(w in s for s in sections)]
        return f"selects no section: {unmatched}" if unmatched else None
    if module in ARGPARSE_MODULES:
        unknown = set(_flags(args)) - _help_options(module)
        return f"unknown options {sorted(unknown)}" if unknown else None
    return None


def test_every_documented_command_exists() -> None:
    commands = _commands()
    assert len(commands) > 20, "few commands found: the scan itself is broken"
    research = {m for where, _, m, _ in commands if where.startswith("docs/research/")}
    assert {"app", "benchmarks"} <= research, research
    problems = [
        f"{where}: python -m {module} {' '.join(args)}: {problem}"
        for where, folder, module, args in commands
        if (problem := _problem(folder, module, args)) is not None
    ]
    assert not problems, "documented commands that do not run as written:\n" + "\n".join(problems)
