"""tests.waiting.wait_for: returns the first truthy value, fails naming what it awaited."""

from __future__ import annotations

import threading

import pytest

from tests.waiting import wait_for


def test_returns_the_first_truthy_value_set_by_another_thread() -> None:
    box: list[int] = []
    threading.Timer(0.05, box.append, (7,)).start()
    assert wait_for(lambda: list(box), 10, what="the timer") == [7]


def test_times_out_naming_what_was_awaited_and_the_last_value() -> None:
    calls: list[int] = []

    def never() -> int:
        calls.append(1)
        return 0

    with pytest.raises(AssertionError, match=r"after 0.05 s waiting for the door \(last: 0\)"):
        wait_for(never, 0.05, interval_s=0.01, what="the door")
    assert len(calls) >= 2  # polled, and once more at the deadline


def test_condition_errors_propagate_and_bad_times_are_refused() -> None:
    with pytest.raises(ZeroDivisionError):
        wait_for(lambda: 1 / 0, 1.0)
    with pytest.raises(ValueError, match="timeout_s"):
        wait_for(lambda: True, 0)
