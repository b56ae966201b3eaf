"""The emulator process (``hil emulator``): drive, encoder and gauge amplifier as CAN nodes.

Every 2 ms tick, on an absolute deadline: SYNC, ENCODER and GAUGE of the state at the tick go out
first (pre-encoded at the end of the previous tick), then the newest valid DRIVE_CMD due at the
tick (its SyncTick, emulator.drive.SetPointQueue) is handed to the drive state machine, the plant
advances one tick, DRIVE_STATUS (10 ms) and HEARTBEAT (100 ms) go out at their periods and the
ground truth row is recorded. Between ticks the node receives and checks frames (E2E, length,
range, id); rejected frames are dropped and counted.
"""

from __future__ import annotations

import queue
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import can
import numpy as np

from emulator.clock import RigClock, lateness_stats
from emulator.drive import Drive, SetPointQueue
from emulator.faults import Fault, apply_plant_fault
from emulator.plant import FlexibleLinkPlant, PlantParams
from emulator.sensors import Encoder, GaugeAmplifier
from emulator.truth import TruthRow
from protocol.bus import OwnEchoFilter
from protocol.frames import NODE_STATES, FrameChecker, FrameEncoder, message
from protocol.live import mark_of, since
from protocol.timing import DRIVE_STATUS_PERIOD_S, HEARTBEAT_PERIOD_S, TS_S, ticks

OWN_FRAMES = ("SYNC", "ENCODER", "GAUGE", "DRIVE_STATUS", "HEARTBEAT_EMULATOR")
OWN_IDS = frozenset(message(n).frame_id for n in OWN_FRAMES)
"""The ids of the frames the emulator sends (it skips them when its bus loops them back)."""
RUNNING = NODE_STATES["RUNNING"]
STATUS_EVERY, HEARTBEAT_EVERY = ticks(DRIVE_STATUS_PERIOD_S), ticks(HEARTBEAT_PERIOD_S)
SECOND = ticks(1.0)
COUNTERS = ("sent", "received", "dropped", "too_early", "lost_frames")
"""The snapshot's entries that count (a later snapshot less an earlier is what came between)."""


class EmulatorNode:
    """Runs the rig's emulated devices on ``bus`` until ``stop()`` or ``duration_s``."""

    plant: FlexibleLinkPlant
    encoder: Encoder
    gauge: GaugeAmplifier
    drive: Drive
    _commands: SetPointQueue[dict[str, float]]
    _cmd_due_tick: int

    def __init__(self, cfg: dict[str, Any], bus: can.BusABC,
                 record: Callable[[TruthRow], None] | None = None,
                 on_second: Callable[[dict[str, Any]], None] | None = None,
                 clock: RigClock | None = None) -> None:
        """``record`` gets the ground truth of every tick (e.g. a rig.records.tickcsv writer's
        ``write``); ``on_second`` a :meth:`snapshot` once a second; ``clock`` the rig clock
        (default: on ``time.perf_counter``, with hil.toml [timing])."""
        self.cfg = cfg
        self.bus = bus
        self._power_on()
        self.frames = FrameEncoder()
        self.checker = FrameChecker()
        self.echo = OwnEchoFilter(OWN_IDS)
        self.clock = clock or RigClock(TS_S, cfg["timing"]["late_threshold_s"],
                                       cfg["timing"]["spin_s"])
        self.sent: Counter[str] = Counter()
        self.record = record
        self.on_second = on_second
        self._drive_cmd_id = message("DRIVE_CMD").frame_id
        self._next_frames: list[tuple[str, can.Message]] = []
        self._stop = False
        self._faults: queue.SimpleQueue[Fault] = queue.SimpleQueue()
        self._corrupt: Counter[int] = Counter()
        self.on_fault: Callable[[Fault, float], None] | None = None
        self.on_reset: Callable[[float], None] | None = None
        self._reset_requested = False

    def inject(self, fault: Fault) -> None:
        """Queue ``fault`` (thread-safe); it takes effect at the next tick, then ``on_fault``
        is called with the rig time [s] at which it did. ValueError when it cannot apply."""
        problem = fault.problem()
        if problem:
            raise ValueError(problem)
        self._faults.put(fault)

    def request_reset(self) -> None:
        """Put the devices back as at power-on at the next tick (thread-safe): the arm at rest
        at 0, the drive, the sensors and the configured plant, as a fresh emulator has them,
        while the rig clock goes on; ``on_reset`` is then called with the rig time [s]."""
        self._reset_requested = True

    def _power_on(self, implausible: int = 0, too_early: int = 0) -> None:
        """The devices as configured, the arm at rest at 0; the drop counts go on from those
        given."""
        cfg = self.cfg
        self.plant = FlexibleLinkPlant(PlantParams.from_config(cfg), TS_S)
        self.plant.reset()
        self.encoder = Encoder.from_config(cfg)
        self.gauge = GaugeAmplifier.from_config(cfg)
        self.drive = Drive.from_config(cfg, TS_S)
        self.drive.envelope.implausible = implausible
        self._commands = SetPointQueue(ticks(cfg["timing"]["set_point_max_lead_s"]))
        self._commands.too_early = too_early
        self._cmd_due_tick = -1

    def stop(self) -> None:
        """Ask the loop to end after the present tick (safe from a signal handler)."""
        self._stop = True

    def run(self, duration_s: float | None = None) -> None:
        """Serve ticks until stopped (or for ``duration_s``)."""
        last_tick = None if duration_s is None else round(duration_s / TS_S) - 1
        self.start()
        while not self._stop:
            tick = self.clock.wait(self._receive)
            self.serve(tick)
            if tick == last_tick:
                break

    def start(self) -> None:
        """Start the rig clock (tick 0 one period from now) with tick 0's frames ready."""
        self._prepare_sensor_frames(0)
        self.clock.start()

    def serve(self, tick: int) -> None:
        """Everything of ``tick`` once its deadline came (``clock.wait``): its sensor frames out,
        the frames received taken, the drive and plant one tick on, the periodic frames."""
        self._send_prepared()
        self._receive(0.0)  # catch-up ticks after a stall have no idle time
        self._step(tick)
        if tick % STATUS_EVERY == 0:
            self._send("DRIVE_STATUS", **self._status_signals(tick))
        if tick % HEARTBEAT_EVERY == 0:
            self._send("HEARTBEAT_EMULATOR", NodeState=RUNNING,
                       UptimeMs=round(tick * TS_S * 1000))
        if self.on_second and tick % SECOND == SECOND - 1:
            self.on_second(self.snapshot())
        self._prepare_sensor_frames(tick + 1)

    @property
    def rx_dropped(self) -> int:
        """Frames rejected: by the checker, DRIVE_CMDs due too far ahead (out of range) and
        implausible set points (the drive's safety envelope)."""
        return self.checker.dropped + self._commands.too_early + self.drive.envelope.implausible

    def snapshot(self, base: dict[str, Any] | None = None) -> dict[str, Any]:
        """Counters and timing so far, for live summaries and reports; with ``base`` (an earlier
        snapshot) those since it (protocol.live)."""
        kept = self.clock.lateness  # appended to by the tick thread: copy its part, no view
        count = len(kept)
        lateness = np.frombuffer(kept[mark_of(base, "lateness"):count], dtype=float)
        return since({
            "t_s": (self.clock.tick + 1) * TS_S,
            "tick": self.clock.tick,
            "marks": {"lateness": count},
            "sent": dict(self.sent),
            "received": {**self.checker.counts,
                         "implausible": self.drive.envelope.implausible},
            "dropped": self.rx_dropped,
            "too_early": self._commands.too_early,
            "lost_frames": self.checker.lost_frames,
            "lateness": lateness_stats(lateness, self.clock.late_threshold_s).as_dict(),
            "drive_state": self.drive.state,
            "fault_code": self.drive.fault_code,
            "theta_m_rad": self.plant.theta_m,
            "gauge_true_nm": self.plant.gauge_torque,
        }, base, COUNTERS)

    # -- per tick -------------------------------------------------------------------------------

    def _prepare_sensor_frames(self, tick: int) -> None:
        gauge, saturated = self.gauge.read(self.plant.gauge_torque)
        self._sample = (self.encoder.read(self.plant.theta_m), gauge)
        low = tick & 0xFFFF
        self._next_frames = [
            ("SYNC", self.frames.encode("SYNC", Tick=tick)),
            ("ENCODER", self.frames.encode("ENCODER", ThetaM=self._sample[0], Tick=low)),
            ("GAUGE", self.frames.encode("GAUGE", GaugeTorque=gauge, Saturated=int(saturated),
                                         Tick=low)),
        ]

    def _send_prepared(self) -> None:
        for i, (name, frame) in enumerate(self._next_frames):
            self.bus.send(self._maybe_corrupt(frame))
            self.sent[name] += 1
            if i == 0:
                self.clock.mark()

    def _apply_faults(self, now: float) -> None:
        if self._reset_requested:
            self._reset_requested = False
            self._power_on(self.drive.envelope.implausible, self._commands.too_early)
            if self.on_reset:
                self.on_reset(now)
        while not self._faults.empty():
            fault = self._faults.get()
            if fault.kind == "corrupt" and fault.frame_id is not None:
                self._corrupt[fault.frame_id] += int(fault.value)
            else:
                apply_plant_fault(self.plant, self.gauge, fault.kind, fault.value)
            if self.on_fault:
                self.on_fault(fault, now)

    def _step(self, tick: int) -> None:
        now = tick * TS_S
        self._apply_faults(now)
        theta_m = self.plant.theta_m
        cmd = self._newest_command(tick)
        if cmd is not None:
            self._cmd_due_tick = int(cmd["SyncTick"])
            self.drive.command(now, cmd["ThetaMRef"], bool(cmd["Enable"]),
                               bool(cmd["FaultReset"]), theta_m)
        set_point = self.drive.tick(now, theta_m)
        self._voltage = self.plant.voltage(set_point)
        if self.record:
            self.record(TruthRow(tick, round(now, 6), round(time.time(), 6), set_point, theta_m,
                                 self.plant.theta_t, self.plant.gauge_torque, self._sample[1],
                                 self._sample[0], self.plant.params.payload_kg, self._voltage,
                                 self.drive.state, self.drive.fault_code, self._cmd_due_tick))
        self.plant.step(set_point)
        self.gauge.advance(TS_S)

    def _status_signals(self, tick: int) -> dict[str, float]:
        limit = self.plant.params.voltage_limit_v
        return {"State": self.drive.state, "FaultCode": self.drive.fault_code,
                "MotorVoltage": max(-limit, min(limit, self._voltage)),
                "VoltageSaturated": int(self.plant.saturated),
                "RxDropped": self.rx_dropped % 65536, "SyncTick": tick & 0xFF}

    def _send(self, name: str, **signals: float) -> None:
        self.bus.send(self._maybe_corrupt(self.frames.encode(name, **signals)))
        self.sent[name] += 1

    def _maybe_corrupt(self, frame: can.Message) -> can.Message:
        if self._corrupt and self._corrupt[frame.arbitration_id] > 0:
            self._corrupt[frame.arbitration_id] -= 1
            frame.data[0] ^= 0xFF
        return frame

    # -- between ticks ----------------------------------------------------------------------------

    def _newest_command(self, tick: int) -> dict[str, float] | None:
        """The newest valid DRIVE_CMD due at this tick that had arrived by its deadline (by its
        receive timestamp), so a stall of this process does not change which set point each tick
        got. Receive timestamps are wall time, the rig clock is monotonic: the offset between them
        is read afresh each tick (a VM's wall clock is slewed: 0.5 % here, 0.2 s in a 40 s run)."""
        wall_minus_clock = time.time() - time.perf_counter()
        return self._commands.take(tick, self.clock.deadline(tick) + wall_minus_clock)

    def _receive(self, timeout_s: float) -> None:
        frame = self.bus.recv(timeout_s)
        while frame is not None:
            self.handle(frame)
            frame = self.bus.recv(0.0)

    def handle(self, frame: can.Message) -> None:
        """Check one received frame (counted by verdict) and queue a DRIVE_CMD that passes the
        checks and the drive's safety envelope."""
        if self.echo.is_echo(frame) or frame.is_error_frame:
            return
        checked = self.checker.check(frame)
        if checked.accepted and frame.arbitration_id == self._drive_cmd_id:
            # relative to the tick of now: after a stall, a command is not further ahead than
            # it was when it came
            tick, stamp = self.clock.tick_now(), int(checked.signals["SyncTick"])
            if self.drive.plausible(self._commands.due_of(tick, stamp),
                                    checked.signals["ThetaMRef"], self.plant.theta_m):
                self._commands.push(tick, stamp, checked.signals, frame.timestamp)
