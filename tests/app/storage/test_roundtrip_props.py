"""Property tests: JSON columns and CSV cells round-trip every value exactly."""

from __future__ import annotations

from typing import Any

from hypothesis import given
from hypothesis import strategies as st

from app.storage.export import _cell, _typed
from app.storage.jsoncol import dumps, loads

finite = st.floats(allow_nan=False, allow_infinity=False)
values = st.recursive(
    st.none() | st.booleans() | finite | st.integers(-(2**130), 2**130) | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=25,
)


@given(values)
def test_json_columns_round_trip(v: Any) -> None:
    assert loads(dumps(v)) == v


@given(finite)
def test_csv_real_cells_round_trip(x: float) -> None:
    assert _typed(_cell(x), "REAL", "t.x") == x


@given(st.integers(-(2**63), 2**63 - 1) | st.none())
def test_csv_integer_cells_round_trip(n: int | None) -> None:
    assert _typed(_cell(n), "INTEGER", "t.n") == n


@given(st.text() | st.sampled_from(["\\N", "\\", "\\\\N", "N"]))
def test_csv_text_cells_round_trip(s: str) -> None:
    assert _typed(_cell(s), "TEXT", "t.s") == s
