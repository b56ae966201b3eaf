"""Ticks whose sensors never reached the controller (lost or cut frames, DESIGN §3), handled
alike by the controller process (controller.node) and SIL (rig.runs.sil): before the step on a
tick's sensors, the ticks missing since the last step are filled with sensors interpolated
between the two steps' (gaps up to MAX_FILL_TICKS) or coasted (up to MAX_COAST_TICKS), so the
model and the estimators stay on the plant's time axis (ControllerCore.fill, .coast). Ticks are
full counts or their low 16 bits (the ENCODER and GAUGE Tick), angles [rad], torques [N·m].
"""

from __future__ import annotations

from typing import Any

from protocol.frames import TICK_STAMP_MODULO

MAX_COAST_TICKS = 2500  # a longer gap (5 s) is a restart of the rig, not missing samples
MAX_FILL_TICKS = 50  # gaps up to this (0.1 s) are filled with interpolated sensors, longer coasted
OLD_TICKS = 8  # sensors up to this many ticks behind the last step are old: already coasted over


class TickGaps:
    """The ticks missing before each step of ``core`` (a ControllerCore or one like it)."""

    def __init__(self, core: Any) -> None:
        self.core = core
        self.last_tick: int | None = None
        self.last_sample = (0.0, 0.0)
        self.filled = self.coasted = 0

    def before_step(self, tick: int, r_rad: float, theta_m_rad: float, gauge_nm: float) -> bool:
        """Fill or coast the ticks between the last step and this one, on ``tick``'s sensors
        and reference ``r_rad``; False when they are old (arrived after a later tick's): not
        to be stepped."""
        if self.is_old(tick):
            return False
        if self.last_tick is not None:
            gap = (tick - self.last_tick - 1) % TICK_STAMP_MODULO
            if 0 < gap <= MAX_FILL_TICKS:
                self._fill(gap, r_rad, theta_m_rad, gauge_nm)
            elif 0 < gap <= MAX_COAST_TICKS:
                self.core.coast(gap)
                self.coasted += gap
        self.last_tick, self.last_sample = tick, (theta_m_rad, gauge_nm)
        return True

    def is_old(self, tick: int) -> bool:
        """``tick``'s sensors arrived after a later tick's (up to OLD_TICKS behind the last
        step): already coasted over, not to be stepped."""
        if self.last_tick is None:
            return False
        return (tick - self.last_tick - 1) % TICK_STAMP_MODULO >= TICK_STAMP_MODULO - OLD_TICKS

    def _fill(self, gap: int, r_rad: float, theta_m_rad: float, gauge_nm: float) -> None:
        """``gap`` ticks before this one never came: stand-ins interpolated between the last
        sensors and these (controller.core.fill)."""
        theta_0, gauge_0 = self.last_sample
        for i in range(1, gap + 1):
            w = i / (gap + 1)
            self.core.fill(r_rad, theta_0 + w * (theta_m_rad - theta_0),
                           gauge_0 + w * (gauge_nm - gauge_0))
        self.filled += gap
