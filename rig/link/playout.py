"""The link's playout timing (DESIGN §4), the gateway's (rig.link.downlink, rig.link.listeners)
and SIL's (rig.link.simlink): when a DRIVE_CMD's forward delay starts, the tick a time falls in,
and how long each SYNC was held on its way up. Times in seconds, ticks of Ts.
"""

from __future__ import annotations

import math
from array import array

from protocol.frames import TICK_STAMP_MODULO

RELEASE_AFTER_DEADLINE_S = 0.0002  # a stamped command lands this long after its tick's deadline:
# the drive takes it at the next tick, with most of a tick to spare for a late release [s]
TICK_SLACK = 1e-9  # of a tick: a time this close after a deadline is taken at that deadline


def command_start(deadline_s: float, held_s: float, arrival_s: float = math.inf) -> float:
    """When the forward delay of a DRIVE_CMD answering the tick whose deadline is
    ``deadline_s`` starts: that deadline plus the return delay that tick's SYNC had (``held_s``)
    plus RELEASE_AFTER_DEADLINE_S, so the round trip is the configured one whenever the answer
    came; not after the command's arrival at the gateway, ``arrival_s``."""
    start = deadline_s + held_s + RELEASE_AFTER_DEADLINE_S
    return arrival_s if arrival_s < start else start  # min(start, arrival_s), without the call


def tick_at(t_s: float, phase_s: float, ts_s: float) -> int:
    """The first tick whose deadline (``phase_s`` + tick·``ts_s``) is at or after ``t_s``: the
    tick a frame landing at ``t_s`` is taken at."""
    return math.ceil((t_s - phase_s) / ts_s - TICK_SLACK)


class SyncHolds:
    """How long each SYNC was held on its way up [s] (the return delay it had, jitter
    included), by the low 16 bits of its tick."""

    __slots__ = ("_held",)

    def __init__(self) -> None:
        self._held = array("d", [math.nan]) * TICK_STAMP_MODULO

    def record(self, tick: int, held_s: float | None) -> None:
        """SYNC ``tick`` (a full count or its low 16 bits) was held ``held_s`` (None: lost)."""
        self._held[tick % TICK_STAMP_MODULO] = math.nan if held_s is None else held_s

    def held_s(self, tick: int, default_s: float) -> float:
        """The hold of SYNC ``tick``; ``default_s`` (the return delay) when it is not known
        (not heard, or lost)."""
        held = self._held[tick % TICK_STAMP_MODULO]
        return default_s if held != held else held
