"""The gateway's view of the rig clock (rig.link.rigclock), its echo filter and timing samples,
on plain numbers."""

from __future__ import annotations

import can
import pytest

from protocol.frames import FrameEncoder
from rig.link.echo import EchoTracker
from rig.link.rigclock import PHASE_WINDOW_S, TickClock

TS = 0.002


def test_late_syncs_do_not_move_the_deadlines() -> None:
    clock = TickClock(TS, max_age_s=1.0)
    late = {5: 0.030, 6: 0.028, 7: 0.001}  # a stall, then catch-up
    for tick in range(20):
        clock.heard(tick, 100.0 + tick * TS + 50e-6 + late.get(tick, 0.0))
    assert clock.phase_s == pytest.approx(100.0 + 50e-6)
    assert clock.deadline_of(6, now=100.1) == pytest.approx(100.0 + 6 * TS + 50e-6)


def test_stamps_are_the_low_16_bits_of_the_newest_such_tick() -> None:
    clock = TickClock(TS, max_age_s=1.0)
    base = 3 * 65536 + 65530
    for tick in range(base, base + 12):  # the low 16 bits wrap inside this run
        clock.heard(tick, tick * TS)
    now = (base + 12) * TS
    assert clock.deadline_of((base + 2) & 0xFFFF, now) == pytest.approx((base + 2) * TS)
    assert clock.deadline_of((base + 9) & 0xFFFF, now) == pytest.approx((base + 9) * TS)


def test_old_or_unknown_stamps_are_not_trusted() -> None:
    clock = TickClock(TS, max_age_s=0.1)
    assert clock.deadline_of(3, now=1.0) is None  # no SYNC heard yet
    for tick in range(200):
        clock.heard(tick, tick * TS)
    assert clock.deadline_of(199, now=199 * TS) == pytest.approx(199 * TS)
    assert clock.deadline_of(100, now=199 * TS) is None  # 0.198 s old


def test_a_restarted_rig_clock_is_learnt_again() -> None:
    clock = TickClock(TS, max_age_s=1.0)
    for tick in range(5000, 5100):
        clock.heard(tick, tick * TS)
    for tick in range(10):  # tick 0 again, 20 s later
        clock.heard(tick, 30.0 + tick * TS)
    assert clock.deadline_of(9, now=30.05) == pytest.approx(30.0 + 9 * TS)


def test_the_phase_follows_a_slow_drift_within_two_windows() -> None:
    clock = TickClock(TS, max_age_s=1.0)
    ticks_per_window = round(PHASE_WINDOW_S / TS)
    for tick in range(3 * ticks_per_window):
        clock.heard(tick, tick * TS * (1 + 1e-5))  # 10 ppm fast
    newest = 3 * ticks_per_window - 1
    assert clock.deadline_of(newest & 0xFFFF, newest * TS * (1 + 2e-5)) == pytest.approx(
        newest * TS * (1 + 1e-5), abs=3 * PHASE_WINDOW_S * 1e-5)


def test_echoes_are_consumed_once_even_when_identical_frames_repeat() -> None:
    frame = FrameEncoder().encode("HEARTBEAT_GATEWAY", NodeState=1)
    other = can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False)
    echo = EchoTracker(loops_back=True, window_s=1.0)
    echo.record(frame, 0.0)
    echo.record(frame, 0.5)
    assert not echo.is_echo(other, 0.6)
    assert echo.is_echo(frame, 0.6) and echo.is_echo(frame, 0.7)
    assert not echo.is_echo(frame, 0.8), "two sent, two echoes"
    echo.record(frame, 1.0)
    assert not echo.is_echo(frame, 2.5), "forgotten after the window"
    assert not EchoTracker(loops_back=False).is_echo(frame, 0.0)


def test_set_point_lateness_is_read_from_the_due_stamps_across_the_16_bit_wrap() -> None:
    import numpy as np

    from rig.runs.merge import _set_point_lateness

    ticks = np.array([65540, 65541, 65542, 65543])
    stamps = np.array([-1, 65541 & 0xFFFF, 65541 & 0xFFFF, (65543 - 3) & 0xFFFF])
    got = _set_point_lateness(ticks, stamps, np.ones(4, dtype=bool))
    assert np.isnan(got[0])
    assert got[1:] == pytest.approx([0.0, TS, 3 * TS])


def test_the_rig_clock_gives_the_tick_a_frame_landing_at_a_time_is_taken_at() -> None:
    from rig.link.rigclock import TickClock

    clock = TickClock(TS, max_age_s=1.0)
    assert clock.tick_at(10.0) is None, "no SYNC heard yet"
    for tick in range(100, 110):
        clock.heard(tick, 3.0 + tick * TS + 40e-6)
    phase = 3.0 + 40e-6
    assert clock.tick_at(phase + 105 * TS) == 105, "on the deadline: that tick"
    assert clock.tick_at(phase + 105 * TS + 1e-6) == 106
    assert clock.tick_at(phase + 336 * TS - 1e-4) == 336


def test_timing_samples_stay_bounded_and_live_lines_see_only_new_ones() -> None:
    from rig.link.stats import RecentSamples, timing_stats_us

    samples = RecentSamples(cap=1000)
    for i in range(10_000):
        samples.append(i * 1e-6)
    assert len(samples.values) < 1000 and samples.total == 10_000
    assert timing_stats_us(samples)["max_us"] == pytest.approx(9999.0)
    seen = samples.total
    samples.extend([1.0, 2.0])
    assert list(samples.since(seen)) == [1.0, 2.0]


def gateway_at_rest():
    from rig import config
    from rig.link.gateway import Gateway
    from tests.conftest import REPO

    cfg = config.load(REPO / "hil.toml")
    bus = can.Bus(interface="virtual", channel="stamps-unit", receive_own_messages=False)
    return Gateway(cfg, bus, session=None), bus, cfg["link"]["forward_delay_s"]


def releases(line) -> list[tuple[float, int]]:
    """(due time, frame id) of everything in ``line``."""
    out = []
    while (release := line.next_release()) is not None:
        out += [(due, frame.arbitration_id) for due, frame in line.pop_released(release)]
    return out


def test_a_heartbeat_between_late_commands_does_not_hold_them_back() -> None:
    from rig.link.downlink import RELEASE_AFTER_DEADLINE_S

    gw, bus, delay = gateway_at_rest()
    try:
        for tick in range(100):
            gw.rig_clock.heard(tick, 10.0 + tick * TS + 50e-6)
        enc = FrameEncoder()
        late = 0.020  # the controller answers 20 ms after each tick
        for tick in range(80, 90):
            now = 10.0 + tick * TS + late
            gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=tick)], now)
            if tick == 84:
                gw.downlink.push([enc.encode("HEARTBEAT_CONTROLLER", NodeState=1)], now)
        got = releases(gw.forward)
    finally:
        bus.shutdown()
    cmds = [t for t, frame_id in got if frame_id == 0x101]
    expected = [10.0 + k * TS + 50e-6 + RELEASE_AFTER_DEADLINE_S + delay for k in range(80, 90)]
    assert cmds == pytest.approx(expected, abs=1e-9)
    beat = next(t for t, frame_id in got if frame_id != 0x101)
    assert beat == pytest.approx(expected[4], abs=1e-9), "rides with the command before it"


def test_one_ticks_frames_go_up_as_one_group() -> None:
    from rig.link.gateway import UP_GATHER_S

    gw, bus, _ = gateway_at_rest()
    try:
        line = gw.back
        for i, t in enumerate((5.0, 5.00007, 5.00014, 5.002, 5.00207)):
            line.push(t, i)
        assert line.group_end(UP_GATHER_S) == pytest.approx(5.00014)
        assert gw._up_group_due() == pytest.approx(5.00014 + UP_GATHER_S)
        assert line.pop_due(5.00014) == [0, 1, 2]
        assert gw._up_group_due() == pytest.approx(5.00207 + UP_GATHER_S)
    finally:
        bus.shutdown()


def test_a_cut_drops_what_arrives_during_it_whatever_its_stamp() -> None:
    from rig.link.delayline import DelayLine

    line: DelayLine[str] = DelayLine(0.46)
    line.cut(1.0, 0.3)
    assert line.push(1.1, "during", start=0.99) is None
    assert line.push(1.31, "after", start=1.29) == pytest.approx(1.29 + 0.46)


def test_items_leave_the_line_their_lead_before_they_are_due_in_order() -> None:
    from rig.link.delayline import DelayLine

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
    from rig.link.delayline import DelayLine

    line: DelayLine[str] = DelayLine(0.46)
    line.push(1.05, "hold", start=1.0, lead=0.3)
    assert line.push(1.06, "answer", start=0.99, lead=0.3) == pytest.approx(1.45)
    assert line.pop_released(1.155) == [], "waits for the hold"
    assert line.pop_released(1.16) == [(pytest.approx(1.46), "hold"),
                                       (pytest.approx(1.45), "answer")]


def test_frames_leave_early_and_commands_are_restamped_only_when_the_rig_clock_is_known() -> None:
    """Without SYNCs heard, a DRIVE_CMD keeps its stamp and leaves when it is due (the drive takes
    it at once); with them it leaves playout_lead_s early, stamped with the tick it is due at, and
    so does a heartbeat riding with it (else it would hold the commands after it back)."""
    from protocol.frames import FrameChecker

    gw, bus, delay = gateway_at_rest()
    try:
        enc, checker = FrameEncoder(), FrameChecker()
        gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=7)], 1.0)
        assert gw.forward.next_release() == pytest.approx(1.0 + delay), "no rig clock: not early"
        gw.forward.pop_released(10.0)
        for tick in range(100):
            gw.rig_clock.heard(tick, 20.0 + tick * TS)
        gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=95)], 20.0 + 95 * TS + 0.003)
        release = gw.forward.next_release()
        [(due, frame)] = gw.forward.pop_released(30.0)
        assert release == pytest.approx(due - gw.lead_s) and gw.lead_s > 0
        checked = checker.check(frame)
        assert checked.verdict == "ok"
        assert checked.signals["SyncTick"] == 95 + round(delay / TS) + 1
        now = 20.0 + 96 * TS + 0.003
        gw.downlink.push([enc.encode("HEARTBEAT_CONTROLLER", NodeState=1)], now)
        gw.downlink.push([enc.encode("DRIVE_CMD", SyncTick=96)], now)
        releases = [gw.forward.next_release()]
        [(beat_due, _)] = gw.forward.pop_released(releases[0])
        assert releases[0] == pytest.approx(beat_due - gw.lead_s)
        assert gw.forward.next_release() == pytest.approx(beat_due + TS - gw.lead_s)
    finally:
        bus.shutdown()
