"""A test-side CAN node: answers each SYNC with a DRIVE_CMD chosen by a script, records frames."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Self

import can

from protocol.frames import FrameEncoder, message

SYNC_ID = message("SYNC").frame_id
DRIVE_CMD_ID = message("DRIVE_CMD").frame_id

# script(tick) -> (theta_m_ref_rad, enable, fault_reset) or None for "send nothing this tick"
Script = Callable[[int], tuple[float, bool, bool] | None]


class Background:
    """Runs ``_background()`` in a daemon thread from ``start()`` until ``stop()``, which sets
    ``_stop`` and joins; the base of the dataclass test peers (their ``__post_init__``)."""

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._background, daemon=True)

    def _background(self) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


@dataclass
class Received:
    timestamp: float
    frame: can.Message


@dataclass
class BusPeer(Background):
    """Runs in a thread; ``inject[tick]`` lists makers of extra frames sent after that tick's
    command: each is called with the last DRIVE_CMD sent and returns the frame to send."""

    bus: can.BusABC
    script: Script
    inject: dict[int, list[Callable[[can.Message], can.Message]]] = field(default_factory=dict)
    last_cmd: can.Message | None = None
    received: list[Received] = field(default_factory=list)
    sent_cmds: dict[int, tuple[float, bool, bool]] = field(default_factory=dict)
    encoder: FrameEncoder = field(default_factory=FrameEncoder)

    def run_for(self, seconds: float) -> None:
        self.start()
        time.sleep(seconds)
        self.stop()

    def encode_cmd(self, theta: float, enable: bool, reset: bool, tick: int) -> can.Message:
        return self.encoder.encode("DRIVE_CMD", ThetaMRef=theta, Enable=int(enable),
                                   FaultReset=int(reset), SyncTick=tick & 0xFFFF)

    def _background(self) -> None:
        while not self._stop.is_set():
            frame = self.bus.recv(0.05)
            if frame is None or frame.arbitration_id == DRIVE_CMD_ID:
                continue
            self.received.append(Received(frame.timestamp, frame))
            if frame.arbitration_id == SYNC_ID:
                self._answer(int.from_bytes(frame.data[2:6], "little"))

    def _answer(self, tick: int) -> None:
        cmd = self.script(tick)
        if cmd is not None:
            self.last_cmd = self.encode_cmd(*cmd, tick)
            self.bus.send(self.last_cmd)
            self.sent_cmds[tick] = cmd
        for make in self.inject.pop(tick, []):
            self.bus.send(make(self.last_cmd))
