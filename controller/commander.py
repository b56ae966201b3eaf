"""Drive commanding of the controller process (DESIGN §3 watchdogs): the Enable / FaultReset bits
of DRIVE_CMD from the drive state last reported in DRIVE_STATUS.

A faulted drive gets FaultReset (without Enable) until it reports DISABLED; a disabled drive gets
Enable; the controller thus takes over again after a watchdog fault or a controller restart
explicitly, as the drive requires.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.frames import DRIVE_STATES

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
