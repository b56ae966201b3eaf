"""The rig end of the operator link (``hil gateway``, DESIGN §1, §4): rig CAN bus <-> Zenoh.

Frames from ``can/down`` are held for the forward delay, then sent on the rig bus (a DRIVE_CMD's
delay counts from the deadline of the tick it answers, rig.link.rigclock, unless
``link.release_from =
"arrival"``). Once the rig clock is known, every forward frame leaves ``link.playout_lead_s``
before it is due and a DRIVE_CMD is restamped with the tick it is due at: the drive holds it until
that tick (a playout buffer, emulator.drive.SetPointQueue), so a release late by less than the lead
(this host's scheduling stalls) does not change the round trip. Frames heard on the rig bus are
held for the return delay, then published on ``can/up`` (everything due at one release goes out as
one sample). Each direction is a ``DelayLine`` (order kept, optional jitter and loss, cut-offs).
The release loop sleeps until the next release time minus ``gateway.spin_s`` and busy-waits the
rest; the release error (when a frame went out - when it was to go out, its due time - its lead
[s]) of the last 2^20 frames of each direction is kept.

Faults on ``fault/<kind>`` that belong to the gateway (``delay`` and ``return-delay`` [s],
``link-cut`` [s, both directions], ``jitter`` [s], ``loss`` [probability], ``corrupt`` of frames
it carries [count]) are applied by the release loop, logged, and acknowledged on ``fault/ack``
with the wall time [s] they took effect; a delay change applies to frames arriving after it.

udp_multicast hands the gateway its own sends back: those echoes are recognised by content and
never forwarded. HEARTBEAT_GATEWAY goes on the rig bus every 100 ms (and up the link, as a rig-bus
frame); the liveliness token is ``alive/gateway``.
"""

from __future__ import annotations

import math
import os
import queue
import select
import threading
import time
from array import array
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import asdict
from typing import Any

import can
import numpy as np

from protocol.frames import (
    TICK_STAMP_MODULO,
    FrameEncoder,
    Layout,
    message,
    restamp,
    tick_stamp,
)
from protocol.link import (
    FaultAck,
    FaultCommand,
    LinkKeys,
    SequenceTracker,
    decode_batch,
    direct_callback,
    encode_batch,
    fault_target,
)
from protocol.timing import HEARTBEAT_PERIOD_S, TS_S
from rig.link.delayline import DelayLine
from rig.link.rigclock import TickClock

RUNNING, STOPPING = 1, 2
ECHO_WINDOW_S = 1.0
LIVE_PERIOD_S = 1.0
MAX_QUEUED_S = 0.5
MAX_TIMING_SAMPLES = 1 << 20  # per figure: 8 MB, the last ~9 min of return-path frames
UP_GATHER_S = 0.0003  # frames due closer than this go up the link as one sample [s]
UP_MAX_HOLD_S = 0.002  # ... but none waits for its group longer than this [s]
SYNC_ID = message("SYNC").frame_id
RELEASE_AFTER_DEADLINE_S = 0.0002  # a stamped command lands this long after its tick's deadline:
# the drive takes it at the next tick, with most of a tick to spare for a late release [s]
SYNC_LAYOUT = Layout.of(SYNC_ID)


class RecentSamples:
    """Timing samples [s]: the most recent ``cap`` of them (the oldest half goes when full), so a
    gateway that runs for days keeps bounded memory; ``total`` counts every sample."""

    __slots__ = ("values", "total", "cap")

    def __init__(self, cap: int = MAX_TIMING_SAMPLES) -> None:
        self.values, self.total, self.cap = array("d"), 0, cap

    def append(self, value: float) -> None:
        self.values.append(value)
        self.total += 1
        if len(self.values) >= self.cap:
            del self.values[: self.cap // 2]

    def extend(self, values: Iterable[float]) -> None:
        for value in values:
            self.append(value)

    def since(self, total: int) -> array:
        """The samples after the first ``total`` (as many of them as are kept)."""
        return self.values[max(0, len(self.values) - (self.total - total)):]


def timing_stats_us(samples_s: RecentSamples | array | list[float]) -> dict[str, float]:
    """Count, p50, p99 and max of time samples [s] in microseconds, and the fraction > 1 ms."""
    if isinstance(samples_s, RecentSamples):
        samples_s = samples_s.values
    a = np.frombuffer(samples_s, dtype=float) if isinstance(samples_s, array) else \
        np.asarray(samples_s, dtype=float)
    if a.size == 0:
        nan = float("nan")
        return {"n": 0, "p50_us": nan, "p99_us": nan, "max_us": nan, "over_1ms": nan}
    us = a * 1e6
    return {"n": int(us.size), "p50_us": float(np.percentile(us, 50)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "over_1ms": float(np.mean(us > 1000.0))}


class EchoTracker:
    """Recognises the gateway's own frames when the bus loops them back (udp_multicast).

    Each sent frame is remembered by content for ``window_s`` [s]; a received frame matching a
    remembered one is that echo (consumed once). Backends without loop-back remember nothing.
    O(1) per frame: the send times are kept per content, and swept once per window.
    """

    def __init__(self, loops_back: bool, window_s: float = ECHO_WINDOW_S) -> None:
        self.loops_back, self.window_s = loops_back, window_s
        self._sent: dict[tuple[int, bytes, bool], deque[float]] = {}
        self._swept = -math.inf
        self._lock = threading.Lock()

    @staticmethod
    def _key(frame: can.Message) -> tuple[int, bytes, bool]:
        return frame.arbitration_id, bytes(frame.data), frame.is_extended_id

    def record(self, frame: can.Message, now: float) -> None:
        """Remember ``frame``, about to be sent at ``now`` [s] (call before sending)."""
        if self.loops_back:
            with self._lock:
                self._sent.setdefault(self._key(frame), deque()).append(now)

    def is_echo(self, frame: can.Message, now: float) -> bool:
        """True (and forgotten) when ``frame`` is one of ours coming back."""
        if not self.loops_back:
            return False
        oldest = now - self.window_s
        with self._lock:
            if now - self._swept > self.window_s:
                self._sweep(oldest)
                self._swept = now
            times = self._sent.get(self._key(frame))
            while times and times[0] < oldest:
                times.popleft()
            if times:
                times.popleft()
                return True
        return False

    def _sweep(self, oldest: float) -> None:
        for key in [k for k, times in self._sent.items() if not times or times[-1] < oldest]:
            del self._sent[key]


class Waker:
    """A self-pipe that wakes the release loop out of select() (from threads or signals)."""

    def __init__(self) -> None:
        self._read, self._write = os.pipe()
        os.set_blocking(self._read, False)
        os.set_blocking(self._write, False)
        self.pending = False
        self._closed = False

    def fileno(self) -> int:
        return self._read

    def wake(self) -> None:
        self.pending = True
        if self._closed:
            return
        try:
            os.write(self._write, b"\0")
        except (BlockingIOError, OSError):
            pass  # already awake (pipe full) or closed

    def drain(self) -> None:
        try:
            while os.read(self._read, 4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def close(self) -> None:
        self._closed = True
        for fd in (self._read, self._write):
            try:
                os.close(fd)
            except OSError:
                pass


def _fileno(bus: can.BusABC) -> int | None:
    try:
        return bus.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return None


def _pop_groups(line: DelayLine[can.Message], now: float
                ) -> list[tuple[float, list[tuple[float, can.Message]]]]:
    """Released items of ``line`` grouped by their release time:
    [(release [s], [(due [s], frame), ...]), ...]."""
    groups = []
    while (release := line.next_release()) is not None and release <= now:
        groups.append((release, line.pop_released(release)))
    return groups


class Gateway:
    """Bridges ``bus`` (the rig's CAN bus) and the Zenoh ``session`` with the link's delays."""

    def __init__(self, cfg: dict[str, Any], bus: can.BusABC, session: Any,
                 log: Callable[[str], None] = print,
                 on_second: Callable[[Gateway], None] | None = None,
                 bus_log: str | None = None) -> None:
        """``bus_log``: a python-can log file (e.g. candump ``.log``) of every frame on the rig
        bus, received or sent by the gateway (it hears them all anyway; flushed each second)."""
        link = cfg["link"]
        self.cfg, self.bus, self.session = cfg, bus, session
        self.log, self.on_second = log, on_second
        self.keys = LinkKeys(cfg["rig"]["name"])
        self.forward: DelayLine[can.Message] = DelayLine(
            link["forward_delay_s"], link["jitter_s"], link["loss"], link["seed"])
        self.lead_s = link["playout_lead_s"]
        self.back: DelayLine[can.Message] = DelayLine(
            link["return_delay_s"], link["jitter_s"], link["loss"], link["seed"] + 1)
        self.spin_s = cfg["gateway"]["spin_s"]
        self.stamped = link["release_from"] == "stamp"
        self.rig_clock = TickClock(TS_S, link["stamp_max_age_s"])
        self.answer_lag_s = RecentSamples()
        self.round_trip_s = RecentSamples()
        self.up_put_s = RecentSamples()
        self.echo = EchoTracker(cfg["bus"]["interface"] == "udp_multicast")
        self.counts: Counter[str] = Counter()
        self.release_error_s = {"forward": RecentSamples(), "return": RecentSamples()}
        self.down_latency_s = RecentSamples()
        self.faults: list[dict[str, Any]] = []
        self._down = SequenceTracker[list[can.Message]]()
        self._lock = threading.Lock()
        self._waker = Waker()
        self._bus_fd = _fileno(bus)
        self._commands: queue.SimpleQueue[FaultCommand] = queue.SimpleQueue()
        self._corrupt: Counter[int] = Counter()
        self._frames = FrameEncoder()
        self._up_seq = 0
        self._last_stamped_start = -math.inf
        self._stopping = False
        self._t0_perf = time.perf_counter()
        self._reader: threading.Thread | None = None
        self._declared: list[Any] = []
        self._bus_log = can.Logger(bus_log) if bus_log else None
        self._log_lock = threading.Lock()

    @property
    def uptime_s(self) -> float:
        """Time since the release loop started [s]."""
        return time.perf_counter() - self._t0_perf

    # -- lifecycle ------------------------------------------------------------------------------

    def declare(self) -> None:
        """Declare the Zenoh publishers, subscribers and the liveliness token."""
        import zenoh

        self._up = self.session.declare_publisher(
            self.keys.can_up, express=True, congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME)
        self._ack = self.session.declare_publisher(self.keys.fault_ack)
        self._declared = [
            self._up, self._ack,
            self.session.declare_subscriber(self.keys.can_down, direct_callback(self._on_down)),
            self.session.declare_subscriber(self.keys.fault(), direct_callback(self._on_fault)),
            self.session.liveliness().declare_token(self.keys.alive("gateway")),
        ]

    def stop(self) -> None:
        """Ask the release loop to end (safe from a signal handler)."""
        self._stopping = True
        self._waker.wake()

    def run(self, duration_s: float | None = None) -> None:
        """Serve the link until ``stop()`` (or for ``duration_s`` [s]); undeclares at the end."""
        if not self._declared:
            self.declare()
        if self._bus_fd is None:
            self._reader = threading.Thread(target=self._read_bus, name="rig-bus", daemon=True)
            self._reader.start()
        start = time.perf_counter()
        self._t0_perf = start
        end = None if duration_s is None else start + duration_s
        next_heartbeat, next_live = start, start + LIVE_PERIOD_S
        try:
            while not self._stopping:
                self._waker.pending = False
                now = time.perf_counter()
                if end is not None and now >= end:
                    break
                if self._bus_fd is not None:
                    self._drain_bus(now)
                self._apply_commands(now)
                self._release(now)
                if now >= next_heartbeat:
                    self._heartbeat(RUNNING, now)
                    next_heartbeat = max(next_heartbeat + HEARTBEAT_PERIOD_S, now)
                if now >= next_live:
                    next_live += LIVE_PERIOD_S
                    self._flush_bus_log()
                    if self.on_second:
                        self.on_second(self)
                self._sleep_until(min(d for d in (self._next_due(), next_heartbeat, next_live, end)
                                      if d is not None))
        finally:
            self._stopping = True
            self._heartbeat(STOPPING, time.perf_counter(), up=False)
            if self._reader is not None:
                self._reader.join(2.0)
            for entity in reversed(self._declared):
                entity.undeclare()
            self._declared = []
            if self._bus_log is not None:
                self._bus_log.stop()
            self._waker.close()

    def _sleep_until(self, due: float) -> None:
        """Wait in select() (rig bus, wake-ups) until ``spin_s`` before ``due``, then spin."""
        remaining = due - time.perf_counter()
        if remaining > self.spin_s:
            fds = [self._waker.fileno()] + ([self._bus_fd] if self._bus_fd is not None else [])
            try:
                ready, _, _ = select.select(fds, [], [], remaining - self.spin_s)
            except InterruptedError:
                return
            if self._waker.fileno() in ready:
                self._waker.drain()
            return
        while time.perf_counter() < due and not self._waker.pending:
            pass

    def _next_due(self) -> float | None:
        with self._lock:
            dues = [d for d in (self.forward.next_release(), self._up_group_due())
                    if d is not None]
            if self._down.holding:
                dues.append(time.perf_counter() + self._down.hold_s / 2)
        return min(dues) if dues else None

    # -- releasing --------------------------------------------------------------------------------

    def _release(self, now: float) -> None:
        with self._lock:
            for batch in self._down.expire(now):
                self._push_forward(batch, now)
            forward = _pop_groups(self.forward, now)
            due = self._up_group_due()
            back = _pop_groups(self.back, now) if due is not None and due <= now else []
        for release, frames in forward:
            for _, frame in frames:
                self._maybe_corrupt(frame)
                t = time.perf_counter()
                self.echo.record(frame, t)
                self.release_error_s["forward"].append(t - release)
                try:
                    self.bus.send(frame)
                    self._log_frame(frame, time.time(), sent=True)
                    self.counts["forwarded"] += 1
                except can.CanError:
                    self.counts["bus_send_errors"] += 1
        if back:
            frames = [frame for _, group in back for _, frame in group]
            for frame in frames:
                self._maybe_corrupt(frame)
            t = time.perf_counter()
            self.release_error_s["return"].extend(t - release for release, group in back
                                                  for _ in group)
            self._up.put(encode_batch(self._up_seq, frames))
            self.up_put_s.append(time.perf_counter() - t)
            self._up_seq += 1
            self.counts["returned"] += len(frames)
            self.counts["up_samples"] += 1

    def _up_group_due(self) -> float | None:
        """When the head group of the return line goes up as one sample (call under the lock):
        UP_GATHER_S after the last of the frames due less than UP_GATHER_S apart (one tick's
        SYNC, ENCODER and GAUGE), at most UP_MAX_HOLD_S after the first."""
        end = self.back.group_end(UP_GATHER_S)
        if end is None:
            return None
        return min(end + UP_GATHER_S, self.back.next_release() + UP_MAX_HOLD_S)

    def _maybe_corrupt(self, frame: can.Message) -> None:
        if self._corrupt and self._corrupt[frame.arbitration_id] > 0:
            self._corrupt[frame.arbitration_id] -= 1
            frame.data[0] ^= 0xFF
            self.counts["corrupted"] += 1

    def _heartbeat(self, state: int, now: float, up: bool = True) -> None:
        frame = self._frames.encode("HEARTBEAT_GATEWAY", NodeState=state,
                                    UptimeMs=round((now - self._t0_perf) * 1000) % 2**32)
        frame.timestamp = time.time()
        self.echo.record(frame, now)
        try:
            self.bus.send(frame)
            self._log_frame(frame, frame.timestamp, sent=True)
        except can.CanError:
            self.counts["bus_send_errors"] += 1
        if up:
            with self._lock:
                self.back.push(time.perf_counter(), frame)

    # -- incoming ---------------------------------------------------------------------------------

    def _on_down(self, sample: Any) -> None:
        now, wall = time.perf_counter(), time.time()
        try:
            batch = decode_batch(sample.payload.to_bytes())
        except ValueError:
            self.counts["bad_samples"] += 1
            return
        self.down_latency_s.append(wall - batch.t_src)
        with self._lock:
            self.counts["down_samples"] += 1
            was_idle = len(self.forward) == 0
            for frames in self._down.push(batch.seq, batch.frames, now):
                self._push_forward(frames, now)
        if was_idle or self._down.holding:
            self._waker.wake()

    def _push_forward(self, frames: list[can.Message], now: float) -> None:
        """Queue frames from can/down. Once the rig clock is known every frame leaves lead_s
        before it is due (a FIFO: one that did not would hold back the commands after it) and a
        DRIVE_CMD is restamped with its due tick; a frame the drive cannot hold (a bad one) is
        rejected there anyway. Before that, frames leave when due, as they came."""
        clock_known = self.rig_clock.tick_at(now) is not None
        lead = self.lead_s if clock_known else 0.0
        for frame in frames:
            due = self.forward.push(now, frame, start=self._forward_start(frame, now), lead=lead)
            if due is not None and clock_known:
                self._restamp(frame, due)
        self.counts["down_frames"] += len(frames)

    def _restamp(self, frame: can.Message, due: float) -> None:
        """Stamp a DRIVE_CMD with the tick it is due at (the first whose deadline is at or after
        ``due`` [s]): the drive holds it until then, though it leaves ``lead_s`` earlier."""
        due_tick = self.rig_clock.tick_at(due)
        answered = None if due_tick is None else restamp(frame, due_tick)
        if answered is not None:
            self.round_trip_s.append(((due_tick - answered) % TICK_STAMP_MODULO) * TS_S)
            self.counts["restamped"] += 1

    def _forward_start(self, frame: can.Message, now: float) -> float:
        """When ``frame``'s forward delay starts (``now`` at the latest; call under the lock).
        ``release_from = "stamp"`` (rig.link.rigclock): a DRIVE_CMD's at the deadline of the tick it
        answers plus that SYNC's return delay (as drawn, jitter included) plus
        RELEASE_AFTER_DEADLINE_S, when that tick is recent; any other frame (a heartbeat) at the
        last command's, so it does not hold back the commands after it. Else at its arrival."""
        if not self.stamped:
            return now
        stamp = tick_stamp(frame)
        if stamp is None:
            recent = now - self._last_stamped_start <= self.rig_clock.max_age_s
            return self._last_stamped_start if recent else now
        deadline = self.rig_clock.deadline_of(stamp, now)
        if deadline is None:
            self.counts["timed_from_arrival"] += 1
            return now
        up = self.rig_clock.up_delay_of(stamp)
        start = min(deadline + (self.back.delay if up is None else up)
                    + RELEASE_AFTER_DEADLINE_S, now)
        self._last_stamped_start = start
        self.answer_lag_s.append(now - start)
        self.counts["timed_from_stamp"] += 1
        return start

    def _from_bus(self, frame: can.Message, now: float) -> None:
        """One frame heard on the rig bus: skip our echoes, queue the rest for can/up, held from
        the moment the bus received it (its timestamp, when plausible) rather than from now."""
        if self.echo.is_echo(frame, now):
            self.counts["echoes_skipped"] += 1
            return
        self._log_frame(frame, frame.timestamp, sent=False)
        now = time.perf_counter()  # with time.time() below: this frame's age, not the batch's
        queued_s = time.time() - frame.timestamp if frame.timestamp else 0.0
        arrival = now - queued_s if 0.0 <= queued_s <= MAX_QUEUED_S else now
        with self._lock:
            release = self.back.push(arrival, frame)
            if frame.arbitration_id == SYNC_ID:
                self._heard_sync(frame, arrival, release)
            self.counts["rig_frames"] += 1

    def _log_frame(self, frame: can.Message, timestamp: float, sent: bool) -> None:
        if self._bus_log is None:
            return
        with self._log_lock:  # the release loop and, on fd-less buses, the reader thread
            self._bus_log(can.Message(timestamp=timestamp, arbitration_id=frame.arbitration_id,
                                      data=frame.data, is_extended_id=frame.is_extended_id,
                                      channel=self.cfg["bus"]["channel"], is_rx=not sent,
                                      check=False))

    def _flush_bus_log(self) -> None:
        file = getattr(self._bus_log, "file", None)
        if file is not None:
            with self._log_lock:
                file.flush()

    def _heard_sync(self, frame: can.Message, arrival: float, release: float | None) -> None:
        """A SYNC heard at ``arrival``, going up at ``release`` (None: dropped); under the lock."""
        if frame.dlc == SYNC_LAYOUT.message.length:
            tick = int(SYNC_LAYOUT.decode(bytes(frame.data))["Tick"])
            self.rig_clock.heard(tick, arrival, None if release is None else release - arrival)

    def _drain_bus(self, now: float) -> None:
        try:
            while (frame := self.bus.recv(0.0)) is not None:
                self._from_bus(frame, now)
        except can.CanError:
            self.counts["bus_recv_errors"] += 1

    def _read_bus(self) -> None:
        """Reader thread, for buses without a file descriptor to select() on."""
        while not self._stopping:
            try:
                frame = self.bus.recv(0.05)
            except can.CanError:
                self.counts["bus_recv_errors"] += 1
                continue
            if frame is not None:
                self._from_bus(frame, time.perf_counter())
                self._waker.wake()

    # -- faults -----------------------------------------------------------------------------------

    def _on_fault(self, sample: Any) -> None:
        kind = self.keys.kind_of(str(sample.key_expr))
        if kind is None:
            return
        try:
            cmd = FaultCommand.decode(kind, sample.payload.to_bytes())
        except ValueError as err:
            self.log(f"gateway: {err}")
            return
        try:
            target = fault_target(kind, cmd.frame_id)
        except (ValueError, KeyError):
            self._commands.put(cmd)  # answered with an error by the release loop
        else:
            if target == "gateway":
                self._commands.put(cmd)
        self._waker.wake()

    def _apply_commands(self, now: float) -> None:
        while not self._commands.empty():
            cmd = self._commands.get()
            error = self._apply(cmd, now)
            ack = FaultAck(cmd.request_id, cmd.kind, cmd.value, cmd.frame_id, "gateway",
                           time.time(), error=error)
            self.faults.append(asdict(ack))
            self._ack.put(ack.encode())

    def _apply(self, cmd: FaultCommand, now: float) -> str | None:
        """Apply one command at ``now``; returns an error text instead when it is not valid."""
        kind, value = cmd.kind, cmd.value
        with self._lock:
            if kind in ("delay", "return-delay", "jitter", "link-cut") and not value >= 0:
                return self._reject(cmd, "value must be >= 0")
            if kind == "delay":
                self.log(f"fault delay: forward delay {self.forward.delay:g} -> {value:g} s")
                self.forward.delay = value
            elif kind == "return-delay":
                self.log(f"fault return-delay: return delay {self.back.delay:g} -> {value:g} s")
                self.back.delay = value
            elif kind == "jitter":
                self.log(f"fault jitter: {self.forward.jitter:g} -> {value:g} s")
                self.forward.jitter = self.back.jitter = value
            elif kind == "loss":
                if not 0 <= value <= 1:
                    return self._reject(cmd, "value must be in [0, 1]")
                self.log(f"fault loss: {self.forward.loss:g} -> {value:g}")
                self.forward.loss = self.back.loss = value
            elif kind == "link-cut":
                self.log(f"fault link-cut: both directions cut for {value:g} s")
                self.forward.cut(now, value)
                self.back.cut(now, value)
            elif kind == "corrupt":
                if cmd.frame_id is None:
                    return self._reject(cmd, "corrupt needs a frame id")
                try:
                    fault_target(kind, cmd.frame_id)
                except KeyError:
                    return self._reject(cmd, f"frame id 0x{cmd.frame_id:X} is not in the DBC")
                if not (value >= 1 and float(value).is_integer()):
                    return self._reject(cmd, "count must be a whole number >= 1")
                self.log(f"fault corrupt: next {value:g} frames 0x{cmd.frame_id:X} get a bad CRC")
                self._corrupt[cmd.frame_id] += int(value)
            else:
                return self._reject(cmd, f"unknown fault kind {kind!r}")
        return None

    def _reject(self, cmd: FaultCommand, why: str) -> str:
        self.log(f"fault {cmd.kind} {cmd.value:g} rejected: {why}")
        return why

    # -- figures ----------------------------------------------------------------------------------

    def snapshot(self) -> dict[str, Any]:
        """Counters, delays and timing so far (also the ``--summary`` JSON)."""
        with self._lock:
            in_flight = {"forward": len(self.forward), "return": len(self.back)}
            dropped = {"forward": self.forward.dropped, "return": self.back.dropped}
            delays = {"forward_delay_s": self.forward.delay, "return_delay_s": self.back.delay,
                      "jitter_s": self.forward.jitter, "loss": self.forward.loss}
        errors = self.release_error_s
        return {
            "t_s": self.uptime_s,
            "counts": dict(self.counts),
            "dropped": dropped,
            "in_flight": in_flight,
            "link": delays,
            "down_sequence": self._down.stats.as_dict(),
            "release_error": {"forward": timing_stats_us(errors["forward"]),
                              "return": timing_stats_us(errors["return"]),
                              "all": timing_stats_us(list(errors["forward"].values)
                                                     + list(errors["return"].values))},
            "down_latency": timing_stats_us(self.down_latency_s),
            "answer_lag": timing_stats_us(self.answer_lag_s),
            "round_trip": timing_stats_us(self.round_trip_s),
            "up_put": timing_stats_us(self.up_put_s),
            "faults": list(self.faults),
        }
