"""The drive's set-point queue: each DRIVE_CMD applied at the tick it is due, not before."""

import pytest

from emulator.drive import SetPointQueue


def test_a_command_due_ahead_waits_for_its_tick_and_then_wins() -> None:
    q: SetPointQueue[str] = SetPointQueue(max_lead_ticks=200)
    assert q.push(1000, 1000 - 3, "answered") and q.push(1000, 1150, "due")
    assert q.take(1000) == "answered", "a stamp in the past is due at once"
    assert q.take(1149) is None
    assert q.take(1150) == "due"
    assert len(q) == 0


def test_the_newest_due_supersedes_the_older_ones() -> None:
    q: SetPointQueue[int] = SetPointQueue(max_lead_ticks=200)
    for i in range(5):
        q.push(10, 100 + i, i)
    assert q.take(103) == 3, "the newest due; 0..2 are dropped"
    assert q.take(110) == 4


def test_a_command_older_than_one_taken_is_never_taken_later() -> None:
    """Held outputs stamped ahead, then the late answers to the sensors they stood in for: each
    answer wins its tick, and a hold is never taken after the newer answer."""
    q: SetPointQueue[str] = SetPointQueue(max_lead_ticks=300)
    for k in range(1, 4):
        q.push(10, 200 + k, f"hold {k}")
    for k in range(1, 4):
        q.push(12, 200 + k, f"answer {k}")
    assert [q.take(200 + k) for k in range(1, 4)] == ["answer 1", "answer 2", "answer 3"]
    q.push(13, 205, "hold 5")
    q.push(14, 204, "answer 4")
    assert q.take(204) == "answer 4"
    assert q.take(205) is None, "hold 5 came before answer 4: superseded"
    assert len(q) == 0


def test_it_waits_for_a_command_to_have_arrived_by_the_ticks_deadline() -> None:
    q: SetPointQueue[str] = SetPointQueue(max_lead_ticks=200)
    q.push(10, 5, "late", arrived_s=1.0102)
    assert q.take(5, arrived_by_s=1.0100) is None, "landed after the deadline: next tick"
    assert q.take(6, arrived_by_s=1.0120) == "late"


def test_stamps_are_16_bit_and_wrap() -> None:
    q: SetPointQueue[str] = SetPointQueue(max_lead_ticks=200)
    tick = 65_530
    assert q.push(tick, (tick + 100) & 0xFFFF, "after the wrap")
    assert q.take(tick + 99) is None
    assert q.take(tick + 100) == "after the wrap"


@pytest.mark.parametrize("ahead", [201, 30_000])
def test_a_stamp_too_far_ahead_is_out_of_range_dropped_and_counted(ahead) -> None:
    q: SetPointQueue[str] = SetPointQueue(max_lead_ticks=200)
    assert not q.push(500, 500 + ahead, "stray")
    assert q.push(500, 700, "at the limit")
    assert q.too_early == 1 and len(q) == 1
