"""The link's delay line (rig.link.delayline): cuts, leads and order, on plain numbers."""

from __future__ import annotations

import pytest

from rig.link.delayline import DelayLine


def test_a_cut_drops_what_arrives_during_it_whatever_its_stamp() -> None:
    line: DelayLine[str] = DelayLine(0.46)
    line.cut(1.0, 0.3)
    assert line.push(1.1, "during", start=0.99) is None
    assert line.push(1.31, "after", start=1.29) == pytest.approx(1.29 + 0.46)


def test_items_leave_the_line_their_lead_before_they_are_due_in_order() -> None:
    line: DelayLine[str] = DelayLine(0.46)
    assert line.push(1.0, "a", lead=0.3) == pytest.approx(1.46)
    line.delay = 0.3
    assert line.push(1.002, "b", start=1.1, lead=0.3) == pytest.approx(1.46), "never due before a"
    assert line.next_release() == pytest.approx(1.16)
    assert line.pop_released(1.159) == []
    assert line.pop_released(1.16) == [(pytest.approx(1.46), "a"), (pytest.approx(1.46), "b")]


def test_an_item_stamped_before_a_queued_one_is_due_at_its_own_time_but_leaves_after_it() -> None:
    """A controller's held output stamped with the tick after its last answer, then the late
    answer to the sensors it waited for: each due one round trip after its own stamp, in the
    order they came (E2E alive counters)."""
    line: DelayLine[str] = DelayLine(0.46)
    line.push(1.05, "hold", start=1.0, lead=0.3)
    assert line.push(1.06, "answer", start=0.99, lead=0.3) == pytest.approx(1.45)
    assert line.pop_released(1.155) == [], "waits for the hold"
    assert line.pop_released(1.16) == [(pytest.approx(1.46), "hold"),
                                       (pytest.approx(1.45), "answer")]
