"""CycleInbox: in-order, exactly-once delivery with gap re-requests and a bounded give-up."""

from __future__ import annotations

from collections import Counter

from app.device.inbox import GAP_GIVE_UP_S, MAX_BACKLOG, CycleInbox


def _c(i: int, seq: int = 1) -> dict[str, int]:
    return {"index": i, "param_seq": seq}


def test_gaps_are_reported_filled_and_duplicates_ignored() -> None:
    stats: Counter[str] = Counter()
    box = CycleInbox(stats)
    box.reset(10)
    assert box.add(_c(10), 0.0) == (False, 0)
    assert box.add(_c(12), 0.1) == (True, 12)  # 11 missing: re-request [11, 12)
    assert [c["index"] for c in box.take(1, 5)] == [10]  # stops at the gap
    assert box.add(_c(12), 0.2) == (True, 12) and stats["duplicate_cycles"] == 1
    assert box.add(_c(11), 0.3) == (False, 0)
    assert [c["index"] for c in box.take(1, 5)] == [11, 12]
    assert box.add(_c(11), 0.4) == (False, 0) and stats["duplicate_cycles"] == 2


def test_other_params_are_discarded_and_put_back_comes_first() -> None:
    stats: Counter[str] = Counter()
    box = CycleInbox(stats)
    for i, seq in enumerate([1, 1, 2, 2, 2]):
        box.add(_c(i, seq), 0.0)
    got = box.take(2, 2)
    assert [c["index"] for c in got] == [2, 3] and stats["cycles_other_params"] == 2
    box.put_back(got)
    assert [c["index"] for c in box.take(2, 3)] == [2, 3, 4]


def test_a_gap_is_given_up_only_after_the_timeout_and_counted_lost() -> None:
    stats: Counter[str] = Counter()
    box = CycleInbox(stats)
    box.add(_c(0), 0.0)
    box.add(_c(2), 0.0)
    assert box.add(_c(3), GAP_GIVE_UP_S - 0.1) == (True, 2)
    assert not stats["cycles_lost"]
    assert box.add(_c(4), GAP_GIVE_UP_S + 0.1) == (False, 0)
    assert stats["cycles_lost"] == 1
    assert [c["index"] for c in box.take(1, 9)] == [0, 2, 3, 4]


def test_tail_missing_only_without_a_later_cycle() -> None:
    box = CycleInbox(Counter())
    box.add(_c(0), 0.0)
    assert box.tail_missing(2) and not box.tail_missing(1)
    box.add(_c(3), 0.0)
    assert not box.tail_missing(4)  # the gap is handled by add()


def test_backlog_is_bounded_dropping_the_oldest() -> None:
    stats: Counter[str] = Counter()
    box = CycleInbox(stats)
    box.add(_c(0), 0.0)
    for i in range(2, MAX_BACKLOG + 60):  # 1 never arrives
        box.add(_c(i), 0.0)
    assert stats["cycles_dropped_backlog"] == 59  # 315 received, 256 kept
    got = box.take(1, MAX_BACKLOG + 60)
    assert len(got) == MAX_BACKLOG and got[0]["index"] == 60 and not stats["cycles_lost"]
    assert box.add(_c(1), 0.0) == (False, 0) and stats["duplicate_cycles"] == 1
