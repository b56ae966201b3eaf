"""Timing constants of the rig, read from the DBC cycle times (the source of frame periods)."""

from protocol.frames import cycle_time_s

TS_S: float = cycle_time_s("SYNC")
"""Rig tick Ts [s]: SYNC, ENCODER, GAUGE and DRIVE_CMD period."""

DRIVE_STATUS_PERIOD_S: float = cycle_time_s("DRIVE_STATUS")
HEARTBEAT_PERIOD_S: float = cycle_time_s("HEARTBEAT_EMULATOR")


def ticks(period_s: float) -> int:
    """Whole ticks in ``period_s`` (at least one)."""
    return max(1, round(period_s / TS_S))
