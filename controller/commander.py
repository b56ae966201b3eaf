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

from protocol.frames import DRIVE_STATES, message, stamp_offset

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
        travel = min(cfg["drive"]["travel_rad"], THETA_REF.maximum, -THETA_REF.minimum)
        return cls(travel - margin, cfg["drive"]["rate_limit_rad_s"] * ts_s - margin)

    def limit(self, tick: int, theta_m_ref_rad: float) -> float:
        """The set point [rad] to send for ``tick`` (a full count or its low 16 bits, as the
        SyncTick stamp) instead of ``theta_m_ref_rad``."""
        u = _clamp(theta_m_ref_rad, -self.travel_rad, self.travel_rad)
        if self._last is not None:
            step = self.max_step_rad * max(1, abs(stamp_offset(tick, self._last[0])))
            u = _clamp(u, self._last[1] - step, self._last[1] + step)
        if u != theta_m_ref_rad:
            self.saturated += 1
        self._last = (tick, u)
        return u


def _clamp(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi), the same number (nan stays nan), without two generic calls."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x
