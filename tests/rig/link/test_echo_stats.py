"""The gateway's echo filter (rig.link.echo) and its bounded timing samples (rig.link.stats)."""

from __future__ import annotations

import can
import pytest

from protocol.frames import FrameEncoder
from rig.link.echo import EchoTracker
from rig.link.stats import RecentSamples, timing_stats_us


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


def test_timing_samples_stay_bounded_and_live_lines_see_only_new_ones() -> None:
    samples = RecentSamples(cap=1000)
    for i in range(10_000):
        samples.append(i * 1e-6)
    assert len(samples.values) < 1000 and samples.total == 10_000
    assert timing_stats_us(samples)["max_us"] == pytest.approx(9999.0)
    seen = samples.total
    samples.extend([1.0, 2.0])
    assert list(samples.since(seen)) == [1.0, 2.0]
