"""The controller's own clamp to the drive's safety envelope (controller.commander.SetPointLimiter):
whatever the controller computes, the set points it sends are ones the drive takes."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from controller.commander import SetPointLimiter
from emulator.drive import SafetyEnvelope
from protocol.frames import FrameChecker, FrameEncoder
from protocol.timing import TS_S
from rig import config

CFG = config.load()


def test_it_clamps_to_the_travel_and_the_rate_and_counts() -> None:
    limiter = SetPointLimiter.from_config(CFG, TS_S)
    travel, step = limiter.travel_rad, limiter.max_step_rad
    assert travel < CFG["drive"]["travel_rad"] and step < CFG["drive"]["rate_limit_rad_s"] * TS_S
    assert limiter.limit(0, 0.1) == 0.1 and limiter.saturated == 0
    assert limiter.limit(1, 3.0) == 0.1 + step
    assert limiter.limit(3, -9.0) == (0.1 + step) - 2 * step
    assert limiter.limit(1000, 9.0) == travel
    assert limiter.saturated == 3


def test_the_tick_stamp_wraps_at_16_bits() -> None:
    limiter = SetPointLimiter.from_config(CFG, TS_S)
    limiter.limit(65535, 0.0)
    assert limiter.limit(0, 3.0) == limiter.max_step_rad, "one tick after, not 65535"


@given(st.lists(st.tuples(st.integers(1, 5), st.floats(allow_nan=True, allow_infinity=True,
                                                       width=32)), min_size=1, max_size=60))
def test_every_set_point_it_sends_is_one_the_drive_takes(steps: list[tuple[int, float]]) -> None:
    limiter = SetPointLimiter.from_config(CFG, TS_S)
    envelope = SafetyEnvelope.from_config(CFG, TS_S)
    encoder, checker = FrameEncoder(), FrameChecker()
    tick = 0
    for gap, u in steps:
        tick += gap
        if math.isnan(u):
            continue  # the node sends nothing for a nan (ControllerNode._send)
        sent = limiter.limit(tick, u)
        frame = encoder.encode("DRIVE_CMD", ThetaMRef=sent, Enable=1, FaultReset=0,
                               SyncTick=tick % 65536)
        received = checker.check(frame)
        assert received.accepted, received
        assert envelope.accept(tick, received.signals["ThetaMRef"]), (tick, u, sent)
    assert envelope.implausible == 0
