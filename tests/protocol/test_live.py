"""Live summaries (protocol.live): the arithmetic of "since", and a summary fetched over real
Zenoh sessions, whole and since an earlier reply."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import LinkError
from protocol.link import LinkKeys
from protocol.live import LiveSummary, fetch_live, mark_of, minus, since, tick_at_wall

KEYS = LinkKeys("bench1")
counts = st.dictionaries(st.sampled_from("abcd"), st.integers(0, 10**6))


@given(counts, counts)
def test_minus_takes_off_what_the_base_has(now, base):
    got = minus(now, base)
    assert got == {k: v - base[k] if k in base else v for k, v in now.items()}
    assert minus({"n": now, "label": "x", "flag": True}, {"n": base, "label": "y",
                                                          "flag": False}) == \
        {"n": got, "label": "x", "flag": True}, "only numbers are taken off"


def test_since_leaves_what_is_not_a_counter():
    now = {"sent": {"SYNC": 10}, "lost_frames": 3, "t_s": 9.0, "marks": {"lateness": 5}}
    base = {"sent": {"SYNC": 4}, "lost_frames": 1, "t_s": 2.0, "marks": {"lateness": 2}}
    assert since(now, base, ("sent", "lost_frames")) == \
        {"sent": {"SYNC": 6}, "lost_frames": 2, "t_s": 9.0, "marks": {"lateness": 5}}
    assert since(now, None, ("sent",)) is now
    assert mark_of(base, "lateness") == 2 and mark_of(None, "lateness") == 0


class Counting:
    """A process's state: a counter and timing samples, summarised like the emulator's."""

    def __init__(self) -> None:
        self.frames, self.samples = 0, []

    def summary(self, base: dict | None) -> dict:
        new = self.samples[mark_of(base, "samples"):]
        return since({"frames": self.frames, "marks": {"samples": len(self.samples)},
                      "max_s": max(new, default=None)}, base, ("frames",))


def test_a_console_gets_what_came_between_two_replies(zenoh_pair):
    rig, console = zenoh_pair
    state = Counting()
    live = LiveSummary(rig, KEYS, "emulator", state.summary)
    try:
        state.frames, state.samples = 100, [0.5, 0.9]
        start = fetch_live(console, KEYS, "emulator")
        assert start["frames"] == 100 and start["max_s"] == 0.9
        assert start["sent_s"] <= start["received_s"]
        state.frames, state.samples = 130, [0.5, 0.9, 0.2, 0.3]
        run = fetch_live(console, KEYS, "emulator", start)
        assert run["frames"] == 30 and run["max_s"] == 0.3, "the run's own figures"
        bad = list(console.get(live.key, payload=b"[1, 2]", timeout=5))
        assert bad[0].err is not None and b"earlier reply" in bad[0].err.payload.to_bytes()
    finally:
        live.undeclare()
    with pytest.raises(LinkError, match="emulator did not answer"):
        fetch_live(console, KEYS, "emulator", timeout_s=0.5)


def test_the_rig_tick_at_a_wall_time_is_taken_midway_through_the_query():
    reply = {"tick": 1000, "sent_s": 50.000, "received_s": 50.002}
    assert tick_at_wall(reply, 50.001, 0.002) == pytest.approx(1000.5)
    assert tick_at_wall(reply, 51.001, 0.002) == pytest.approx(1500.5), "500 ticks a second"
