"""Drive commanding of the controller process (DESIGN §3 watchdogs): the Enable / FaultReset bits
of DRIVE_CMD from the drive state last reported in DRIVE_STATUS.

A faulted drive gets FaultReset (without Enable) until it reports DISABLED; a disabled drive gets
Enable; the controller thus takes over again after a watchdog fault or a controller restart
explicitly, as the drive requires.

The controller keeps its set points inside the drive's safety envelope (DESIGN §3) itself
(:class:`SetPointLimiter`): a set point the drive would drop as implausible is clamped to the
nearest one it takes, and counted as a saturation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from protocol.frames import DRIVE_STATES, TICK_STAMP_MODULO, message

DISABLED, ENABLED, FAULT = DRIVE_STATES["DISABLED"], DRIVE_STATES["ENABLED"], DRIVE_STATES["FAULT"]


@dataclass
class DriveCommander:
    """Tracks the reported drive state; ``bits()`` gives (enable, fault_reset) for the next cmd."""

    drive_state: int | None = None
    resets_sent: int = 0

    def on_status(self, state: int) -> None:
        self.drive_state = state

    def bits(self) -> tuple[bool, bool]:
        if self.drive_state == FAULT:
            self.resets_sent += 1
            return False, True
        return True, False

    @property
    def engaged(self) -> bool:
        """True when the drive reports ENABLED (the set points are being applied)."""
        return self.drive_state == ENABLED


THETA_REF = message("DRIVE_CMD").get_signal_by_name("ThetaMRef")
HALF_STAMP = TICK_STAMP_MODULO // 2  # stamp offsets are in [-HALF_STAMP, HALF_STAMP)


@dataclass
class SetPointLimiter:
    """Clamps set points to ±``travel_rad`` [rad] and to ``max_step_rad`` [rad] per tick from
    the last one, one DBC step (ThetaMRef's scale) inside the drive's bounds so that the encoded
    value passes them too; ``saturated`` counts the set points it changed."""

    travel_rad: float = math.inf
    max_step_rad: float = math.inf
    saturated: int = 0
    _last: tuple[int, float] | None = field(default=None, repr=False)

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float) -> SetPointLimiter:
        """hil.toml [drive] travel_rad, rate_limit_rad_s (the drive's envelope) and the DBC's
        ThetaMRef range."""
        margin = THETA_REF.scale
        lowest, highest = THETA_REF.minimum, THETA_REF.maximum
        if lowest is None or highest is None:
            raise ValueError("DRIVE_CMD.ThetaMRef: the DBC must give its range")
        travel = min(cfg["drive"]["travel_rad"], highest, -lowest)
        return cls(travel - margin, cfg["drive"]["rate_limit_rad_s"] * ts_s - margin)

    def limit(self, tick: int, theta_m_ref_rad: float) -> float:
        """The set point [rad] to send for ``tick`` (a full count or its low 16 bits, as the
        SyncTick stamp) instead of ``theta_m_ref_rad``. Run every tick, so the clamps
        (min(max(x, lo), hi), nan staying nan) and protocol.frames.stamp_offset are written out."""
        u, travel = theta_m_ref_rad, self.travel_rad
        if u < -travel:
            u = -travel
        if u > travel:
            u = travel
        last = self._last
        if last is not None:
            last_tick, last_u = last
            ticks = (tick - last_tick + HALF_STAMP) % TICK_STAMP_MODULO - HALF_STAMP
            if ticks < 0:
                ticks = -ticks
            step = self.max_step_rad * (ticks if ticks > 1 else 1)
            if u < last_u - step:
                u = last_u - step
            if u > last_u + step:
                u = last_u + step
        if u != theta_m_ref_rad:
            self.saturated += 1
        self._last = (tick, u)
        return u
