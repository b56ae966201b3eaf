"""The controller process (``hil controller``): the ControllerCore as a CAN node on any bus.

Event driven: each tick's ENCODER + GAUGE pair (matched by their Tick) is one controller step, and
its DRIVE_CMD goes out at once, so the controller adds no clock phase of its own to the loop. When
the sensors go stale (none for ``timing.sensor_stale_s``) it keeps sending its held output every
Ts, stamped with the ticks after the last it answered, and reports it; the answers to late
sensors then supersede those holds at the drive (emulator.drive.SetPointQueue). While the drive
reports no ENABLED the core tracks the held arm, and takes over bumplessly when it does
(controller.takeover). Ticks whose
sensors never came are filled with interpolated sensors (gaps up to MAX_FILL_TICKS) or coasted
(longer), so the estimators keep the plant's time axis. The Enable / FaultReset bits come from
the drive state in DRIVE_STATUS (controller.commander). Delay fits run beside the tick loop
(controller.fitting). What ``hil replay`` needs beyond the steps goes to ``record_event`` as
(core tick, event): the fit events (controller.fitting.FIT_EVENTS) and REFERENCE, the operator's
first reference (before it the arm is held where it was found).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import can

from controller.commander import DriveCommander, SetPointLimiter
from controller.core import ControllerCore
from controller.fitting import FitRunner
from controller.gaps import TickGaps
from controller.outbox import Outbox
from controller.takeover import TakeOver
from protocol.bus import OwnEchoFilter
from protocol.frames import (
    NODE_STATES,
    TICK_STAMP_MODULO,
    Checked,
    FrameChecker,
    FrameEncoder,
    message,
)
from protocol.timing import HEARTBEAT_PERIOD_S, TS_S

if TYPE_CHECKING:
    from concurrent.futures import Executor, Future

OWN_FRAMES = ("DRIVE_CMD", "HEARTBEAT_CONTROLLER")
OWN_IDS = frozenset(message(n).frame_id for n in OWN_FRAMES)
"""The ids of the frames the controller sends (it skips them when its bus loops them back)."""
RUNNING = NODE_STATES["RUNNING"]
SENSOR_FRAME_IDS = frozenset(message(n).frame_id for n in ("ENCODER", "GAUGE"))
TELEMETRY_EVERY = 10
REFERENCE = "reference"  # the event of the operator's first reference


class StepRow(NamedTuple):
    """One controller step as the process records it (angles [rad], torques [N·m], times [s]):
    the sensors' tick, the time since start, the operator reference (before the first, where
    the arm is held), the set point sent, the sensors, the model in use and the sentinels
    (ControllerCore.TRACE_FIELDS), how long the step took [µs], whether the sensors were stale,
    the core's tick count before the step, and whether the drive was engaged (reported ENABLED:
    else the core tracked the held arm)."""

    tick: int
    t_s: float
    reference_rad: float
    theta_m_ref_sent_rad: float
    theta_m_rad: float
    gauge_nm: float
    tip_estimate_rad: float
    omega_hat: float
    k_hat: float
    tau_hat: float
    mu_hat: float
    omega_ratio: float
    tau_ratio: float
    omega_locked: float  # 0/1, nan: not reported (a controller under test)
    tau_locked: float
    identifying: float
    step_us: float
    stale: int
    core_tick: int
    engaged: int


class ControllerNode:
    """Runs ``core`` against ``bus`` until ``stop()``; ``reference()`` gives the tip reference
    [rad] (None before the first: the arm is held where it is)."""

    def __init__(self, cfg: dict[str, Any], bus: can.BusABC, core: ControllerCore,
                 reference: Callable[[], float | None] = lambda: 0.0,
                 publish: Callable[[dict[str, Any]], None] | None = None,
                 record: Callable[[StepRow], None] | None = None,
                 record_event: Callable[[int, str], None] | None = None,
                 fit_worker: tuple[Executor, Future] | None = None) -> None:
        """``publish`` gets the telemetry every TELEMETRY_EVERY steps, ``record`` every step
        (e.g. a rig.records.tickcsv writer's ``write``), ``record_event`` the events between
        steps (module docstring); ``fit_worker`` is one started earlier
        (controller.fitting.start_worker)."""
        self.bus, self.core, self.reference, self.publish = bus, core, reference, publish
        self.record, self.record_event = record, record_event
        self.stale_s = cfg["timing"]["sensor_stale_s"]
        self.frames = FrameEncoder()
        self.checker = FrameChecker()
        self.commander = DriveCommander()
        self.limiter = SetPointLimiter.from_config(cfg, TS_S)
        self.fits = FitRunner(core.supervisor, cfg["estimator"]["fit_runner"], record_event,
                              fit_worker)
        self.echo = OwnEchoFilter(OWN_IDS)
        self.outbox = Outbox(bus)
        self._pending: dict[int, dict[str, float]] = {}
        self._holds_since_step = 0
        self._referenced = False
        self.takeover = TakeOver.from_config(cfg, TS_S, core.supervisor.take_over_reference)
        self.gaps = TickGaps(core)
        self._last_sensor = self._last_sent = self._last_heartbeat = -math.inf
        self._t0 = time.monotonic()
        self.steps = self.stale_sends = self.dropped_at_start = 0
        self._stale = False
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def run(self, duration_s: float | None = None,
            on_ready: Callable[[bool], None] | None = None, ready_within_s: float = 0.0) -> None:
        """Serve until stopped or for ``duration_s``; the fit worker is stopped at the end.
        ``on_ready(worker_up)`` is called once, when the fit worker is up or ``ready_within_s``
        [s] have passed without it: the loop serves the drive meanwhile (a restarted controller
        takes over without waiting for its worker), and what queued while the worker's start
        took the CPU is dropped then, so that the run starts on live sensors."""
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        ready_by = time.monotonic() + ready_within_s
        self.dropped_at_start = self._drop_backlog()
        try:
            while not self._stop and time.monotonic() < end:
                frame = self.bus.recv(TS_S)
                now = time.monotonic()
                if frame is not None:
                    self._handle(frame, now)
                    self.outbox.caught_up()
                self.fits.poll()
                if on_ready is not None and (self.fits.ready or now >= ready_by):
                    self.dropped_at_start += self._drop_backlog()
                    on_ready(self.fits.ready)
                    on_ready = None
                self._keep_alive(now, idle=frame is None
                                 or frame.arbitration_id not in SENSOR_FRAME_IDS)
        finally:
            self.outbox.flush()
            self.fits.close()

    def _drop_backlog(self) -> int:
        """Skip the frames queued so far (while this process or its fit worker was starting):
        the controller starts on live sensors, not on a backlog it would answer too late. They
        are still checked, so that their counters are not taken for lost frames and the drive
        state stays current."""
        n = 0
        while (frame := self.bus.recv(0.0)) is not None:
            n += 1
            self._check(frame)
        return n

    def snapshot(self) -> dict[str, Any]:
        return {"steps": self.steps, "dropped_at_start": self.dropped_at_start,
                "stale_sends": self.stale_sends, "saturated": self.limiter.saturated,
                "batched_sends": {"samples": self.outbox.batches,
                                  "frames": self.outbox.held_frames},
                "coasted_ticks": self.gaps.coasted, "filled_ticks": self.gaps.filled,
                "received": dict(self.checker.counts), "lost_frames": self.checker.lost_frames,
                "drive_state": self.commander.drive_state, "fit": self.fits.stats(),
                "telemetry": self.core.telemetry(), "lock_events": self.core.lock_events,
                "restart_events": self.core.restart_events}

    # -- frames ---------------------------------------------------------------------------------

    def _check(self, frame: can.Message) -> Checked | None:
        """``frame`` through the E2E and DBC checks (own echoes and error frames skipped); a
        DRIVE_STATUS updates the drive state. The accepted frame, else None."""
        if self.echo.is_echo(frame) or frame.is_error_frame:
            return None
        checked = self.checker.check(frame)
        if not checked.accepted:
            return None
        if checked.name == "DRIVE_STATUS":
            self.commander.on_status(int(checked.signals["State"]))
        return checked

    def _handle(self, frame: can.Message, now: float) -> None:
        checked = self._check(frame)
        if checked is None:
            return
        sig = checked.signals
        if checked.name in ("ENCODER", "GAUGE"):
            tick = int(sig["Tick"])
            sample = self._pending.setdefault(tick, {})
            sample[checked.name] = sig["ThetaM" if checked.name == "ENCODER" else "GaugeTorque"]
            if len(sample) == 2:
                del self._pending[tick]
                self._step(tick, sample["ENCODER"], sample["GAUGE"], now)
            if len(self._pending) > 8:
                self._pending.pop(min(self._pending))

    def _step(self, tick: int, theta_m: float, gauge: float, now: float) -> None:
        """One controller step on the sensors of ``tick``; ticks that never came are filled
        (short gaps) or coasted first, so the model and the estimators stay on the plant's time
        axis. The core steps with the drive engaged, else it tracks the held arm."""
        if self.gaps.is_old(tick):
            return  # an old pair arriving late: already coasted over
        r_operator = self._operator_reference()
        r = self.takeover.reference(r_operator, self.commander.engaged, theta_m)
        self.gaps.before_step(tick, r, theta_m, gauge)
        tracking = self.takeover.tracking
        start = time.perf_counter_ns()
        u = (self.core.track if tracking else self.core.step)(r, theta_m, gauge)
        step_us = (time.perf_counter_ns() - start) / 1e3
        self.fits.submit_if_wanted()
        self._last_sensor, self._stale, self._holds_since_step = now, False, 0
        self.steps += 1
        sent = self._send(u, now, tick)
        if self.record or (self.publish and self.steps % TELEMETRY_EVERY == 0):
            shown = self.takeover.value if r_operator is None else r_operator
            tel = self.core.telemetry()
            if self.record:
                self._record(tick, now, shown, sent, theta_m, gauge, tel, step_us, not tracking)
            if self.publish and self.steps % TELEMETRY_EVERY == 0:
                self.publish({**tel, "reference_rad": shown, "stale": self._stale,
                              "drive_state": self.commander.drive_state, "steps": self.steps})

    def _operator_reference(self) -> float | None:
        """The operator's tip reference [rad], None before the first one came (e.g. a restarted
        controller: the arm is then held where it was found); its arrival is recorded."""
        r = self.reference()
        if r is not None and not self._referenced:
            self._referenced = True
            if self.record_event:
                self.record_event(self.core.supervisor.tick, REFERENCE)
        return r

    def _keep_alive(self, now: float, idle: bool) -> None:
        """Heartbeat; and the held output while the sensors are stale, which they are only when
        no sensor frame waits to be read (``idle``): after a stall of this process, the sensors
        queued meanwhile are stepped first. The k-th hold since the last step is stamped with
        the k-th tick after that step's, the tick it stands in for."""
        if idle and now - self._last_sensor > self.stale_s and now - self._last_sent >= TS_S:
            self._stale = True
            held = self.core.hold()
            if held == held:
                self.stale_sends += 1
                self._holds_since_step += 1
                self._send(held, now, self.gaps.last_tick + self._holds_since_step)
        if now - self._last_heartbeat >= HEARTBEAT_PERIOD_S:
            self._last_heartbeat = now
            self.outbox.send(self.frames.encode("HEARTBEAT_CONTROLLER", NodeState=RUNNING,
                                                UptimeMs=round((now - self._t0) * 1000)))

    def _send(self, u: float, now: float, stamp: int) -> float:
        """Send set point ``u`` [rad] stamped with the SYNC tick it answers (``stamp``): the
        sensors' tick for a step, the tick it stands in for for a held output; returns the set
        point sent, after the limiter (nan: none)."""
        if u != u:
            return u
        u = self.limiter.limit(stamp, u)
        enable, reset = self.commander.bits()
        self.outbox.send(self.frames.encode("DRIVE_CMD", ThetaMRef=u, Enable=int(enable),
                                            FaultReset=int(reset),
                                            SyncTick=stamp % TICK_STAMP_MODULO))
        self._last_sent = now
        return u

    def _record(self, tick: int, now: float, r: float, u: float, theta_m: float, gauge: float,
                tel: dict[str, Any], step_us: float, engaged: bool) -> None:
        assert self.record is not None
        self.record(StepRow(tick, round(now - self._t0, 6), r, u, theta_m, gauge,
                            tel["tip_estimate_rad"], tel["omega_hat"], tel["k_hat"],
                            tel["tau_hat"], tel["mu_hat"], tel["omega_ratio"], tel["tau_ratio"],
                            _flag(tel["omega_locked"]), _flag(tel["tau_locked"]),
                            _flag(tel["identifying"]), round(step_us, 1), int(self._stale),
                            int(tel["tick"]) - 1, int(engaged)))


def _flag(value: Any) -> float | int:
    """A telemetry flag as 0/1, or nan when the controller under test does not report it."""
    return value if value != value else int(value)
