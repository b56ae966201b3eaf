"""Drive state machine and set-point watchdog (DESIGN.md §3).

States DISABLED, ENABLED, FAULT (DBC DRIVE_STATUS.State). The drive follows the newest valid
DRIVE_CMD while ENABLED; otherwise it holds the position it had when it left ENABLED.
- DISABLED -> ENABLED on a command with Enable = 1 (and FaultReset = 0);
- ENABLED -> DISABLED on a command with Enable = 0;
- ENABLED -> FAULT(WATCHDOG) when no valid command arrived for ``watchdog_s``;
- FAULT -> DISABLED only on a command with FaultReset = 1; commands never re-enable a faulted
  drive by themselves, so a controller that comes back must reset and enable explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.frames import choice_values

_STATE = choice_values("DRIVE_STATUS", "State")
_FAULT = choice_values("DRIVE_STATUS", "FaultCode")
DISABLED, ENABLED, FAULT = _STATE["DISABLED"], _STATE["ENABLED"], _STATE["FAULT"]
NO_FAULT, WATCHDOG = _FAULT["NONE"], _FAULT["WATCHDOG"]


@dataclass
class Drive:
    """The drive's command handling; times in seconds of rig time."""

    watchdog_s: float
    state: int = DISABLED
    fault_code: int = NO_FAULT
    hold_rad: float = 0.0
    set_point_rad: float = 0.0
    last_command_s: float | None = None
    faulted_at_s: float | None = None

    def command(self, now_s: float, theta_m_ref: float, enable: bool, fault_reset: bool,
                theta_m_rad: float) -> None:
        """Apply one valid DRIVE_CMD received at ``now_s``; ``theta_m_rad`` is the motor angle."""
        self.last_command_s = now_s
        if self.state == FAULT:
            if fault_reset:
                self.state, self.fault_code = DISABLED, NO_FAULT
            return
        if self.state == DISABLED and enable and not fault_reset:
            self.state = ENABLED
        elif self.state == ENABLED and not enable:
            self._leave_enabled(DISABLED, NO_FAULT, theta_m_rad)
        if self.state == ENABLED:
            self.set_point_rad = theta_m_ref

    def tick(self, now_s: float, theta_m_rad: float) -> float:
        """Check the watchdog at ``now_s``; returns the set point to apply this tick [rad]."""
        if self.state == ENABLED and (self.last_command_s is None
                                      or now_s - self.last_command_s >= self.watchdog_s - 1e-9):
            self._leave_enabled(FAULT, WATCHDOG, theta_m_rad)
            self.faulted_at_s = now_s
        return self.set_point_rad if self.state == ENABLED else self.hold_rad

    def _leave_enabled(self, state: int, code: int, theta_m_rad: float) -> None:
        self.state, self.fault_code, self.hold_rad = state, code, theta_m_rad
