"""The rig clock as the gateway learns it from the SYNCs (rig.link.rigclock), on plain numbers."""

from __future__ import annotations

import pytest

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


def test_the_rig_clock_gives_the_tick_a_frame_landing_at_a_time_is_taken_at() -> None:
    clock = TickClock(TS, max_age_s=1.0)
    assert clock.tick_at(10.0) is None, "no SYNC heard yet"
    for tick in range(100, 110):
        clock.heard(tick, 3.0 + tick * TS + 40e-6)
    phase = 3.0 + 40e-6
    assert clock.tick_at(phase + 105 * TS) == 105, "on the deadline: that tick"
    assert clock.tick_at(phase + 105 * TS + 1e-6) == 106
    assert clock.tick_at(phase + 336 * TS - 1e-4) == 336
