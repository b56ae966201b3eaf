"""Drive state machine and set-point watchdog (DESIGN.md §3).

States DISABLED, ENABLED, FAULT (DBC DRIVE_STATUS.State). The drive follows the newest valid
DRIVE_CMD due at the tick while ENABLED; otherwise it holds the position it had when it left
ENABLED.
- DISABLED -> ENABLED on a command with Enable = 1 (and FaultReset = 0);
- ENABLED -> DISABLED on a command with Enable = 0;
- ENABLED -> FAULT(WATCHDOG) when no valid command was taken for ``watchdog_s`` (a command is
  taken at the tick it is due: SetPointQueue);
- FAULT -> DISABLED only on a command with FaultReset = 1; commands never re-enable a faulted
  drive by themselves, so a controller that comes back must reset and enable explicitly.

The safety envelope (DESIGN §3, :class:`SafetyEnvelope`) judges every command before it is
queued: valid E2E is no proof of a sane set point (a random frame passes CRC-8 once in 256). An
implausible one is dropped and counted; ``drive.implausible_fault_count`` of them in a row fault
the drive (BAD_COMMAND), and so does the motor lagging its set point by more than
``drive.following_error_rad`` (FOLLOWING_ERROR). A faulted drive holds position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from protocol.frames import DRIVE_STATES, TICK_STAMP_MODULO, choice_values, stamp_offset

T = TypeVar("T")

_FAULT = choice_values("DRIVE_STATUS", "FaultCode")
DISABLED, ENABLED, FAULT = DRIVE_STATES["DISABLED"], DRIVE_STATES["ENABLED"], DRIVE_STATES["FAULT"]
NO_FAULT, WATCHDOG = _FAULT["NONE"], _FAULT["WATCHDOG"]
BAD_COMMAND, FOLLOWING_ERROR = _FAULT["BAD_COMMAND"], _FAULT["FOLLOWING_ERROR"]
HALF_STAMP = TICK_STAMP_MODULO // 2  # stamp offsets are in [-HALF_STAMP, HALF_STAMP)


@dataclass
class SafetyEnvelope:
    """What a set point may be: within ±``travel_rad`` [rad], and at most ``max_step_rad`` [rad]
    per tick of due time from the last one accepted, the ticks counted since the last one judged
    (so forged set points every tick never earn the allowance of a gap); ``fault_after``
    implausible ones in a row (0: never) trip it. ``implausible`` counts those dropped."""

    travel_rad: float = math.inf
    max_step_rad: float = math.inf
    fault_after: int = 0
    implausible: int = 0
    run: int = 0
    _accepted_rad: float | None = field(default=None, repr=False)
    _judged_tick: int = field(default=0, repr=False)

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float) -> SafetyEnvelope:
        """hil.toml [drive]: travel_rad, rate_limit_rad_s, implausible_fault_count."""
        d = cfg["drive"]
        return cls(d["travel_rad"], d["rate_limit_rad_s"] * ts_s, d["implausible_fault_count"])

    def accept(self, due_tick: int, theta_ref_rad: float) -> bool:
        """True when the set point due at ``due_tick`` is plausible (then it is the last one)."""
        ok = math.isfinite(theta_ref_rad) and abs(theta_ref_rad) <= self.travel_rad
        if ok and self._accepted_rad is not None:
            ticks = abs(due_tick - self._judged_tick) or 1  # at least one (ticks are ints)
            ok = abs(theta_ref_rad - self._accepted_rad) <= self.max_step_rad * ticks
        self._judged_tick = due_tick
        if ok:
            self._accepted_rad, self.run = theta_ref_rad, 0
        else:
            self.implausible += 1
            self.run += 1
        return ok

    @property
    def tripped(self) -> bool:
        return 0 < self.fault_after <= self.run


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
    envelope: SafetyEnvelope = field(default_factory=SafetyEnvelope)
    following_error_rad: float = math.inf

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float) -> Drive:
        """hil.toml timing.watchdog_s and the envelope of [drive]."""
        return cls(cfg["timing"]["watchdog_s"], envelope=SafetyEnvelope.from_config(cfg, ts_s),
                   following_error_rad=cfg["drive"]["following_error_rad"])

    def plausible(self, due_tick: int, theta_m_ref: float, theta_m_rad: float) -> bool:
        """Judge a command before it is queued (:class:`SafetyEnvelope`); a run of implausible
        ones faults the drive (BAD_COMMAND) where the motor is, ``theta_m_rad``."""
        ok = self.envelope.accept(due_tick, theta_m_ref)
        if not ok and self.envelope.tripped and self.state != FAULT:
            self._fault(BAD_COMMAND, theta_m_rad, self.last_command_s)
        return ok

    def command(self, now_s: float, theta_m_ref: float, enable: bool, fault_reset: bool,
                theta_m_rad: float) -> None:
        """Apply one valid DRIVE_CMD taken at ``now_s``; ``theta_m_rad`` is the motor angle."""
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
        """Check the watchdog and the following error at ``now_s``; returns the set point to
        apply this tick [rad]."""
        if self.state == ENABLED:
            last = self.last_command_s
            if last is None or now_s - last >= self.watchdog_s - 1e-9:
                self._fault(WATCHDOG, theta_m_rad, now_s)
            elif abs(self.set_point_rad - theta_m_rad) > self.following_error_rad:
                self._fault(FOLLOWING_ERROR, theta_m_rad, now_s)
        return self.set_point_rad if self.state == ENABLED else self.hold_rad

    def _fault(self, code: int, theta_m_rad: float, now_s: float | None) -> None:
        self._leave_enabled(FAULT, code, theta_m_rad)
        self.faulted_at_s = now_s

    def _leave_enabled(self, state: int, code: int, theta_m_rad: float) -> None:
        self.state, self.fault_code, self.hold_rad = state, code, theta_m_rad


class SetPointQueue(Generic[T]):
    """Set points waiting for the tick they are due at (DRIVE_CMD.SyncTick, low 16 bits).

    A command answering tick s comes from the controller stamped s, already due; the link's
    gateway restamps it with the tick it is due at after the link delay and releases it up to
    ``link.playout_lead_s`` early, so a late release within that lead does not change the tick
    the drive takes it. At each tick the drive takes the newest command (the last to arrive) of
    those due; a command older than one taken is never taken later (a held output the controller
    sent while its sensors were late is superseded by the answer to those sensors). A stamp more
    than ``max_lead_ticks`` ahead of the tick it arrives in is out of range: dropped, counted.
    """

    def __init__(self, max_lead_ticks: int) -> None:
        self.max_lead_ticks = max_lead_ticks
        self._queue: list[tuple[int, int, float, T]] = []  # (due tick, arrival no., at [s], item)
        self._arrivals = 0
        self._taken = -1
        self.too_early = 0

    @staticmethod
    def due_of(tick: int, stamp: int) -> int:
        """The full tick count a stamp (low 16 bits) arriving during ``tick`` is due at."""
        return tick + stamp_offset(stamp, tick)

    def push(self, tick: int, stamp: int, item: T, arrived_s: float = 0.0) -> bool:
        """Queue ``item`` stamped ``stamp`` arriving during ``tick`` (the full count) at
        ``arrived_s``; False (and counted) when it is due more than ``max_lead_ticks`` ahead."""
        # due_of, protocol.frames.stamp_offset written out (per tick)
        due = tick + (stamp - tick + HALF_STAMP) % TICK_STAMP_MODULO - HALF_STAMP
        if due - tick > self.max_lead_ticks:
            self.too_early += 1
            return False
        queue, entry = self._queue, (due, self._arrivals, arrived_s, item)
        self._arrivals += 1
        if not queue or queue[-1][0] <= due:  # the usual case: due after the ones queued
            queue.append(entry)
            return True
        i = len(queue)
        while i > 0 and queue[i - 1][0] > due:
            i -= 1
        queue.insert(i, entry)
        return True

    def take(self, tick: int, arrived_by_s: float = float("inf")) -> T | None:
        """The newest item due at ``tick`` that had arrived by ``arrived_by_s``, unless one that
        arrived after it was taken before; None when there is none."""
        queue = self._queue
        if not queue or queue[0][0] > tick:
            return None
        if len(queue) == 1 or queue[1][0] > tick:  # the usual case: one due, at the head
            _, arrival, at_s, item = queue[0]
            if at_s > arrived_by_s:
                return None
            del queue[0]
            if arrival > self._taken:
                self._taken = arrival
                return item
            return None
        newest, keep, i, size = None, [], 0, len(queue)
        while i < size and queue[i][0] <= tick:
            entry = queue[i]
            if entry[2] > arrived_by_s:
                keep.append(entry)  # landed after this tick's deadline: a later tick's
            elif entry[1] > self._taken:
                self._taken, newest = entry[1], entry[3]
            i += 1
        queue[:i] = keep
        return newest

    def __len__(self) -> int:
        return len(self._queue)
