"""Session states and event kinds: one StrEnum each (app.session.vocabulary), and the doc, the UI
and every event or state the code can record agree with them."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from app.session import records
from app.session.vocabulary import ENDED_STATES, EventKind, SessionState, event_kind, session_state

ROOT = Path(__file__).resolve().parents[3]
DOC = (ROOT / "docs" / "dev" / "stream-messages.md").read_text()


def _doc_list(pattern: str) -> set[str]:
    m = re.search(pattern, DOC, flags=re.S)
    assert m, pattern
    text = re.sub(r"\([^)]*\)", "", m.group(1))  # drop the explanations in brackets
    return {w.strip(" .\n") for w in text.split(",") if w.strip(" .\n")}


def test_the_stream_doc_lists_exactly_the_enums() -> None:
    assert _doc_list(r"`kind` is one of:(.*?)\.\n") == set(EventKind)
    assert _doc_list(r"`state` is one of(.*?)\.\n") == set(SessionState)


def test_the_ui_knows_the_ended_states() -> None:
    js = (ROOT / "static" / "js" / "live.js").read_text()
    m = re.search(r"const TERMINAL = new Set\(\[(.*?)\]\)", js)
    assert m
    assert {s.strip(' "') for s in m.group(1).split(",")} == set(ENDED_STATES)


def _literal_first_args(calls: set[str], position: int) -> list[tuple[str, str]]:
    """(file:line, value) of every string literal passed at `position` to one of `calls`."""
    found = []
    for f in sorted((ROOT / "app").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if not isinstance(node, ast.Call):
                continue
            name = getattr(node.func, "attr", getattr(node.func, "id", ""))
            if name in calls and len(node.args) > position:
                arg = node.args[position]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    found.append((f"{f.relative_to(ROOT)}:{node.lineno}", arg.value))
    return found


def test_every_event_kind_the_code_records_is_a_member() -> None:
    kinds = _literal_first_args({"_event"}, 0) + _literal_first_args({"event"}, 2)
    assert len(kinds) > 15, kinds  # the scan sees the engine's and the manager's events
    bad = [(where, k) for where, k in kinds if k not in set(EventKind)]
    assert not bad, bad


def test_every_state_the_code_sets_is_a_member() -> None:
    states = _literal_first_args({"_state"}, 0) + _literal_first_args({"set_state"}, 2)
    assert len(states) > 8, states
    bad = [(where, s) for where, s in states if s not in set(SessionState)]
    assert not bad, bad


def test_unknown_values_are_refused_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match="estop_released"):
        event_kind("exploded")
    with pytest.raises(ValueError, match="estopped"):
        session_state("hacked")
    with pytest.raises(ValueError, match="unknown event kind"):
        records.event("s", 0, "exploded", "m", "tester")
    assert records.event("s", 0, "estop", "m", "tester")["kind"] == "estop"
