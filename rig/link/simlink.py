"""The operator link as SIL runs it (``hil sim``, rig.runs.sil; DESIGN §4): the gateway's two
delay lines and draws (rig.link.delayline.link_lines: loss and jitter of each frame drawn from
``link.seed`` forward and ``link.seed + 1`` on the return, keyed by its CAN id and tick, so a
frame gets the draw it gets in the gateway), its playout timing (rig.link.playout) and its link
faults (rig.link.faults: delay jumps, jitter, loss, cuts), on the rig clock of SIL (tick k's
deadline at k·Ts), with numbers instead of frames.

Return: each tick the rig bus's frames go up as the gateway queues them, each with its own
draw and order kept: SYNC, ENCODER, GAUGE, DRIVE_STATUS every 10 ms and the emulator's and the
gateway's heartbeats every 100 ms (those three carry nothing SIL uses, but a late one holds back
the frames after it). A tick's sensors reach the controller with the later of its ENCODER and
GAUGE; a tick that lost either never does (the controller fills or coasts it: controller.gaps).

Forward: a set point answering tick s starts its delay at s's deadline plus the hold s's SYNC had
on the way up plus RELEASE_AFTER_DEADLINE_S (over a link the answer always comes later than that,
so the gateway's cap at its arrival never binds), is due after the forward delay and its jitter
(never before the one sent before it, unless its SYNC was lost: then it is timed from the return
delay, as in the gateway), leaves ``link.playout_lead_s`` before and is taken by the drive at the
first tick at or after it is due; a lost one never arrives, and the drive keeps the newest one
due. The controller's heartbeat rides with the commands every 100 ms.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from protocol.frames import message
from protocol.link import FaultCommand
from protocol.timing import DRIVE_STATUS_PERIOD_S, HEARTBEAT_PERIOD_S, TS_S, ticks
from rig.link.delayline import DelayLine, link_lines
from rig.link.faults import LinkFaults
from rig.link.playout import SyncHolds, command_start, tick_at

SYNC_ID, ENCODER_ID, GAUGE_ID, STATUS_ID, DRIVE_CMD_ID = (
    message(name).frame_id for name in ("SYNC", "ENCODER", "GAUGE", "DRIVE_STATUS", "DRIVE_CMD"))
RIG_BEATS = tuple(message(n).frame_id for n in ("HEARTBEAT_EMULATOR", "HEARTBEAT_GATEWAY"))
CONTROLLER_BEAT = message("HEARTBEAT_CONTROLLER").frame_id
STATUS_EVERY, HEARTBEAT_EVERY = ticks(DRIVE_STATUS_PERIOD_S), ticks(HEARTBEAT_PERIOD_S)
TICK_SLACK_S = 1e-9  # a time this close to a tick's deadline counts as at it [s]

Sensors = tuple[int, float, float]
"""A tick's sensors as they reach the controller: (tick, θm [rad], Γ̂ [N·m])."""


class SimLink:
    """Both directions of the link of hil.toml ``[link]`` on SIL's ticks."""

    def __init__(self, link_cfg: dict[str, Any], first_tick: int = 0,
                 log: Callable[[str], None] = lambda _: None) -> None:
        """``first_tick``: the rig tick of SIL's tick 0, which the frames' draws are keyed by
        (``sil.first_tick``)."""
        self.forward: DelayLine[tuple[int, float]]
        self.back: DelayLine[Sensors]
        self.forward, self.back = link_lines(link_cfg)
        self.lead_s = link_cfg["playout_lead_s"]
        self.faults = LinkFaults(self.forward, self.back, log)
        self.holds = SyncHolds()
        self.round_trips: Counter[int] = Counter()  # due tick - answered tick: set points
        self.first_tick = first_tick

    @property
    def nominal_round_trip_s(self) -> float:
        """The nominal round trip [s]: forward + return delay + one tick of transport."""
        return self.forward.delay + self.back.delay + TS_S

    def up(self, k: int, theta_m_rad: float, gauge_nm: float) -> None:
        """The rig bus's frames of tick ``k`` onto the return line (they arrive at its
        deadline), with that tick's sensors. Without jitter or loss they are all due together:
        one stands for them."""
        now, back = k * TS_S, self.back
        if not (back.jitter or back.loss):
            due = back.push(now, (k, theta_m_rad, gauge_nm))
            self.holds.record(k, None if due is None else due - now)
            return
        tick = self.first_tick + k
        sync = back.due(now, key=(SYNC_ID, tick))
        self.holds.record(k, None if sync is None else sync - now)
        if back.due(now, key=(ENCODER_ID, tick)) is None:
            back.due(now, key=(GAUGE_ID, tick))
        else:
            back.push(now, (k, theta_m_rad, gauge_nm), key=(GAUGE_ID, tick))
        if tick % STATUS_EVERY == 0:
            back.due(now, key=(STATUS_ID, tick))
        if tick % HEARTBEAT_EVERY == 0:
            for beat in RIG_BEATS:
                back.due(now, key=(beat, tick))

    def arrived(self, k: int) -> list[Sensors]:
        """The sensors that reached the controller by tick ``k``'s deadline, oldest first."""
        return self.back.pop_due(k * TS_S + TICK_SLACK_S)

    def send(self, stamp: int, theta_m_ref_rad: float) -> None:
        """A set point answering tick ``stamp`` onto the forward line (module docstring)."""
        forward = self.forward
        start = command_start(stamp * TS_S, self.holds.held_s(stamp, self.back.delay))
        if not (forward.jitter or forward.loss):  # no draws: no key, no heartbeat held back
            forward.push(start, (stamp, theta_m_ref_rad), start, self.lead_s)
            return
        tick = self.first_tick + stamp
        forward.push(start, (stamp, theta_m_ref_rad), start, self.lead_s, (DRIVE_CMD_ID, tick))
        if forward.jitter and tick % HEARTBEAT_EVERY == 0:  # else it holds nothing back
            forward.due(start, start=start, key=(CONTROLLER_BEAT, tick))

    def released(self, k: int) -> list[tuple[int, float]]:
        """(due tick, set point) of the set points reaching the drive by tick ``k``'s deadline,
        in the order they were sent."""
        out, trips = [], self.round_trips
        for due, (stamp, u) in self.forward.pop_released(k * TS_S + TICK_SLACK_S):
            tick = tick_at(due, 0.0, TS_S)
            trips[tick - stamp] += 1
            out.append((tick, u))
        return out

    def summary(self) -> dict[str, float]:
        """Frames lost per direction and the round trip of the set points that reached the
        drive (due tick - answered tick, as the gateway's ``round_trip``) [s]."""
        trips = np.repeat(list(self.round_trips), list(self.round_trips.values())) * TS_S
        figures = {"round_trip_p50_s": 50.0, "round_trip_p99_s": 99.0, "round_trip_max_s": 100.0}
        return {"forward_lost": self.forward.dropped, "return_lost": self.back.dropped,
                **{name: float(np.percentile(trips, q)) if trips.size else math.nan
                   for name, q in figures.items()}}

    def apply(self, kind: str, value: float, k: int) -> None:
        """Apply the link fault ``kind`` (protocol.faults, owner gateway) at tick ``k``'s
        deadline, as the gateway does (a cut then ends at a deadline too: the frames of that tick
        pass); ValueError when it cannot be applied."""
        why = self.faults.apply(FaultCommand(kind, value), k * TS_S - TICK_SLACK_S)
        if why is not None:
            raise ValueError(f"fault {kind} {value:g}: {why}")
