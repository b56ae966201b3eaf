"""The rig end of the operator link (``hil gateway``, DESIGN §1, §4): rig CAN bus <-> Zenoh.

Frames from ``can/down`` go onto the forward line (rig.link.downlink: timed from the tick they
answer, restamped with the tick they are due at, released ``link.playout_lead_s`` early) and out
on the rig bus; frames heard on the rig bus go onto the return line (rig.link.listeners) and up
on ``can/up``, everything due at one release as one sample. Each direction is a ``DelayLine``
(order kept, optional jitter and loss, cut-offs). The release loop sleeps in select() until the
next release time minus ``gateway.spin_s`` and busy-waits the rest; the release error (when a
frame went out - when it was to go out) of the last 2^20 frames of each direction is kept.

Faults on ``fault/<kind>`` that belong to the gateway (rig.link.faults) are applied by the
release loop, logged, and acknowledged on ``fault/ack`` with the wall time [s] they took effect.
HEARTBEAT_GATEWAY goes on the rig bus every 100 ms (and up the link, as a rig-bus frame); the
liveliness token is ``alive/gateway``.
"""

from __future__ import annotations

import select
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import can

from protocol.frames import NODE_STATES, FrameEncoder
from protocol.link import LinkKeys, encode_batch
from protocol.live import LiveSummary, mark_of, since
from protocol.sessions import direct_callback
from protocol.timing import HEARTBEAT_PERIOD_S, TS_S
from rig.link.delayline import DelayLine, link_lines
from rig.link.downlink import DownLink
from rig.link.echo import EchoTracker
from rig.link.faults import FaultRequests, LinkFaults
from rig.link.listeners import RigBusInput, RigClockListener, UpLink
from rig.link.rigclock import TickClock
from rig.link.stats import RecentSamples, timing_stats_us
from rig.link.waker import Waker
from rig.records.buslog import BusLog

RUNNING, STOPPING = NODE_STATES["RUNNING"], NODE_STATES["STOPPING"]
LIVE_PERIOD_S = 1.0
COUNTERS = ("counts", "dropped", "down_sequence")
"""The snapshot's entries that count (a later snapshot less an earlier is what came between)."""
UP_GATHER_S = 0.0003  # frames due closer than this go up the link as one sample [s]
UP_MAX_HOLD_S = 0.002  # ... but none waits for its group longer than this [s]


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
        self.forward: DelayLine[can.Message]
        self.back: DelayLine[can.Message]
        self.forward, self.back = link_lines(link)
        self.spin_s = cfg["gateway"]["spin_s"]
        self.rig_clock = TickClock(TS_S, link["stamp_max_age_s"])
        self.counts: Counter[str] = Counter()
        self.echo = EchoTracker(cfg["bus"]["interface"] == "udp_multicast")
        self.release_error_s = {"forward": RecentSamples(), "return": RecentSamples()}
        self.up_put_s = RecentSamples()
        self._lock = threading.Lock()
        self._waker = Waker()
        self.uplink = UpLink(self.back, self._lock, self.rig_clock)
        self.downlink = DownLink(link, self.forward, self.rig_clock, self.uplink, self._lock,
                                 self.counts, self._waker.wake)
        self.link_faults = LinkFaults(self.forward, self.back, log)
        self.requests = FaultRequests(self.keys, self.link_faults, self._lock, self._waker.wake,
                                      log)
        self.bus_log = BusLog(bus_log, cfg["bus"]["channel"]) if bus_log else None
        sinks = [s for s in (self.bus_log, self.uplink) if s is not None]
        self.rig_bus = RigBusInput(self.echo, [*sinks, RigClockListener(self.rig_clock,
                                                                         self._lock)],
                                   self.counts)
        self._bus_fd = _fileno(bus)
        self._frames = FrameEncoder()
        self._up_seq = 0
        self._stopping = False
        self._t0_perf = time.perf_counter()
        self._declared: list[Any] = []

    @property
    def lead_s(self) -> float:
        """How long before it is due a forward frame leaves [s] (``link.playout_lead_s``)."""
        return self.downlink.lead_s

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
            self.session.declare_subscriber(self.keys.can_down,
                                            direct_callback(self.downlink.on_sample)),
            self.session.declare_subscriber(self.keys.fault(),
                                            direct_callback(self.requests.on_sample)),
            self.session.liveliness().declare_token(self.keys.alive("gateway")),
            LiveSummary(self.session, self.keys, "gateway", self.snapshot),
        ]

    def stop(self) -> None:
        """Ask the release loop to end (safe from a signal handler)."""
        self._stopping = True
        self._waker.wake()

    def run(self, duration_s: float | None = None) -> None:
        """Serve the link until ``stop()`` (or for ``duration_s`` [s]); undeclares at the end.
        A bus without a file descriptor to select() on is read by a ``can.Notifier``."""
        if not self._declared:
            self.declare()
        notifier = None
        if self._bus_fd is None:
            self.rig_bus.on_frame = self._waker.wake
            notifier = can.Notifier(self.bus, [self.rig_bus], timeout=0.05)
        start = time.perf_counter()
        self._t0_perf = start
        end = None if duration_s is None else start + duration_s
        try:
            self._serve(start, end)
        finally:
            self._stopping = True
            self._heartbeat(STOPPING, time.perf_counter(), up=False)
            if notifier is not None:
                notifier.stop(2.0)
            for entity in reversed(self._declared):
                entity.undeclare()
            self._declared = []
            if self.bus_log is not None:
                self.bus_log.stop()
            self._waker.close()

    def _serve(self, start: float, end: float | None) -> None:
        next_heartbeat, next_live = start, start + LIVE_PERIOD_S
        while not self._stopping:
            self._waker.pending = False
            now = time.perf_counter()
            if end is not None and now >= end:
                break
            if self._bus_fd is not None:
                self._drain_bus()
            self.requests.apply_pending(now, self._ack.put, self.rig_clock.tick_at)
            self._release(now)
            if now >= next_heartbeat:
                self._heartbeat(RUNNING, now)
                next_heartbeat = max(next_heartbeat + HEARTBEAT_PERIOD_S, now)
            if now >= next_live:
                next_live += LIVE_PERIOD_S
                if self.bus_log is not None:
                    self.bus_log.flush()
                if self.on_second:
                    self.on_second(self)
            self._sleep_until(min(d for d in (self._next_due(), next_heartbeat, next_live, end)
                                  if d is not None))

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
            dues = [d for d in (self.forward.next_release(), self._up_group_due(),
                                self.downlink.next_due(time.perf_counter())) if d is not None]
        return min(dues) if dues else None

    def _drain_bus(self) -> None:
        try:
            while (frame := self.bus.recv(0.0)) is not None:
                self.rig_bus.on_message_received(frame)
        except can.CanError:
            self.counts["bus_recv_errors"] += 1

    # -- releasing --------------------------------------------------------------------------------

    def _release(self, now: float) -> None:
        with self._lock:
            self.downlink.expire(now)
            forward = _pop_groups(self.forward, now)
            due = self._up_group_due()
            back = _pop_groups(self.back, now) if due is not None and due <= now else []
        for release, frames in forward:
            for _, frame in frames:
                self._send(frame, release)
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

    def _send(self, frame: can.Message, release: float) -> None:
        """Put one forward frame on the rig bus, ``release`` [s] being when it was to go."""
        self._maybe_corrupt(frame)
        t = time.perf_counter()
        self.echo.record(frame, t)
        self.release_error_s["forward"].append(t - release)
        try:
            self.bus.send(frame)
            if self.bus_log is not None:
                self.bus_log.sent(frame, time.time())
            self.counts["forwarded"] += 1
        except can.CanError:
            self.counts["bus_send_errors"] += 1

    def _maybe_corrupt(self, frame: can.Message) -> None:
        if self.link_faults.maybe_corrupt(frame):
            self.counts["corrupted"] += 1

    def _up_group_due(self) -> float | None:
        """When the head group of the return line goes up as one sample (call under the lock):
        UP_GATHER_S after the last of the frames due less than UP_GATHER_S apart (one tick's
        SYNC, ENCODER and GAUGE), at most UP_MAX_HOLD_S after the first."""
        end = self.back.group_end(UP_GATHER_S)
        if end is None:
            return None
        return min(end + UP_GATHER_S, self.back.next_release() + UP_MAX_HOLD_S)

    def _heartbeat(self, state: int, now: float, up: bool = True) -> None:
        frame = self._frames.encode("HEARTBEAT_GATEWAY", NodeState=state,
                                    UptimeMs=round((now - self._t0_perf) * 1000) % 2**32)
        frame.timestamp = time.time()
        self.echo.record(frame, now)
        try:
            self.bus.send(frame)
            if self.bus_log is not None:
                self.bus_log.sent(frame, frame.timestamp)
        except can.CanError:
            self.counts["bus_send_errors"] += 1
        if up:
            with self._lock:
                tick = self.rig_clock.newest
                self.back.push(time.perf_counter(), frame,
                               key=None if tick is None else (frame.arbitration_id, tick))

    # -- figures ----------------------------------------------------------------------------------

    def snapshot(self, base: dict[str, Any] | None = None) -> dict[str, Any]:
        """Counters, delays and timing so far (also the ``--summary`` JSON); with ``base`` (an
        earlier snapshot) those since it (protocol.live)."""
        with self._lock:
            in_flight = {"forward": len(self.forward), "return": len(self.back)}
            dropped = {"forward": self.forward.dropped, "return": self.back.dropped}
            delays = {"forward_delay_s": self.forward.delay, "return_delay_s": self.back.delay,
                      "jitter_s": self.forward.jitter, "loss": self.forward.loss}
        down = self.downlink
        stores = {"forward": self.release_error_s["forward"],
                  "return": self.release_error_s["return"], "down_latency": down.latency_s,
                  "answer_lag": down.answer_lag_s, "round_trip": down.round_trip_s,
                  "up_put": self.up_put_s}
        totals = {name: store.total for name, store in stores.items()}  # then the samples up
        new = {name: store.since(mark_of(base, name))[:max(0, totals[name] - mark_of(base, name))]
               for name, store in stores.items()}  # to them: none counted twice or missed
        answered = list(self.requests.answered)
        return since({
            "t_s": self.uptime_s,
            "tick": self.rig_clock.newest,
            "marks": {**totals, "faults": len(answered)},
            "counts": dict(self.counts),
            "dropped": dropped,
            "in_flight": in_flight,
            "link": delays,
            "down_sequence": down.sequence.stats.as_dict(),
            "release_error": {"forward": timing_stats_us(new["forward"]),
                              "return": timing_stats_us(new["return"]),
                              "all": timing_stats_us(new["forward"] + new["return"])},
            **{name: timing_stats_us(new[name])
               for name in ("down_latency", "answer_lag", "round_trip", "up_put")},
            "faults": answered[mark_of(base, "faults"):],
        }, base, COUNTERS)
