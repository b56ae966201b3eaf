"""Software-in-the-loop run (``hil sim``, DESIGN §1): the emulator's plant and sensors, the link
and the controller core in one process, deterministic for a seed.

The link is the gateway's (rig.link.simlink): the sensors of tick k reach the controller after
the return delay (and jitter, order kept) unless a frame of theirs is lost; the controller steps
on each tick's sensors as they come, filling or coasting the ticks that never came first
(controller.gaps, as the bus controller does), and its set point answering tick k is due at the
drive at the first tick after k's deadline + the SYNC's return hold + the forward delay (and
jitter) has run out, restamped as the gateway does. The true round trip the controller sees is
therefore (d_forward + d_return + 1)·Ts without jitter. As on the bus, the link releases each set
point ``link.playout_lead_s`` before it is due and the drive holds it until then
(emulator.drive.SetPointQueue), so a host stall (``[sil]``) shorter than that lead changes
nothing. The drive's Enable / FaultReset bits follow its own state at once (on the bus they
come back in DRIVE_STATUS over the link).
"""

from __future__ import annotations

import math
import struct
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.commander import SetPointLimiter
from controller.core import ControllerCore
from controller.gaps import TickGaps
from emulator.drive import FAULT, Drive, SetPointQueue
from emulator.faults import apply_plant_fault
from emulator.plant import FlexibleLinkPlant, PlantParams
from emulator.sensors import Encoder, GaugeAmplifier
from protocol.errors import ScenarioError
from protocol.faults import EVENTS, GATEWAY
from protocol.timing import TS_S
from rig.link.simlink import SimLink
from rig.scenario import Event, Scenario
from rig.under_test import build_core

RECORDED = (
    "t_s", "reference_rad", "theta_m_ref_sent_rad", "theta_m_rad", "encoder_rad",
    "gauge_meas_nm", "gauge_true_nm", "theta_t_rad", "theta_m_ref_applied_rad",
    *ControllerCore.TRACE_FIELDS, "tau_truth", "payload_kg", "drive_state",
)
DERIVED = ("omega_truth", "k_truth", "mu_truth")
ROW = struct.Struct(f"{len(RECORDED)}d")  # one tick's RECORDED values: packing them as doubles
# costs less than a tuple kept for np.array, or array("d").extend (which converts item by item)
COLUMNS = RECORDED + DERIVED
SIL_EVENTS = ("payload", "delay", "return_delay", "gauge_offset", "gauge_drift", "gauge_noise",
              "link_cut", "jitter", "loss")


@dataclass
class SimResult:
    """Per-tick trace (COLUMNS), lock events, event log and cost figures of one run."""

    scenario: str
    trace: dict[str, np.ndarray]
    locks: list[dict[str, Any]]
    events: list[dict[str, Any]]
    step_us: np.ndarray
    wall_s: float
    restarts: list[dict[str, Any]] = field(default_factory=list)
    cfg: dict[str, Any] = field(repr=False, default_factory=dict)
    core: Any = field(repr=False, default=None)  # the controller at the end (a ControllerCore
    # or a controller under test adapted to one, controller.under_test.PythonCore)
    cut_short: bool = False  # interrupted (Ctrl-C) before the scenario's end
    safety: dict[str, int] = field(default_factory=dict)  # envelope counts (DESIGN §3)
    link: dict[str, float] = field(default_factory=dict)  # SimLink.summary, ticks filled, coasted

    @property
    def realtime_factor(self) -> float:
        t = self.trace["t_s"]
        if t.size == 0:
            return 0.0
        return t[-1] / self.wall_s if self.wall_s > 0 else float("inf")


class HostStalls:
    """The bus run's host stalls, for SIL: at ``rate_hz`` the link's forward release stops for
    an exponential time of mean ``mean_s`` [s]; the set points released meanwhile reach the drive
    together when it ends (the drive takes the newest due). ``rate_hz = 0``: none (the default)."""

    def __init__(self, rate_hz: float, mean_s: float, seed: int) -> None:
        self._p = rate_hz * TS_S
        self._mean_ticks = mean_s / TS_S
        self._rng = np.random.default_rng(seed)
        self._until = -1
        self.stalled_ticks = 0

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> HostStalls:
        s = cfg["sil"]
        return cls(s["stall_rate_hz"], s["stall_mean_s"], cfg["link"]["seed"] + 7)

    @property
    def active(self) -> bool:
        """Whether any stall can happen (``rate_hz`` > 0): else :meth:`holds` is always False."""
        return self._p > 0

    def holds(self, k: int) -> bool:
        """True when tick ``k``'s released set points are held back."""
        if k >= self._until and self._p > 0 and self._rng.random() < self._p:
            self._until = k + 1 + int(self._rng.exponential(self._mean_ticks))
        held = k < self._until
        self.stalled_ticks += held
        return held


class _Rig:
    """Plant, sensors and drive of the emulator, advanced one tick at a time."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.params = PlantParams.from_config(cfg)
        self.plant = FlexibleLinkPlant(self.params, TS_S)
        self.plant.reset()
        self.encoder = Encoder.from_config(cfg)
        self.gauge = GaugeAmplifier.from_config(cfg)
        self.gauge.skip(cfg["sil"]["first_tick"])  # its noise as the emulator's at that tick
        self.drive = Drive.from_config(cfg, TS_S)
        self.set_points: SetPointQueue[float] = SetPointQueue(
            round(cfg["timing"]["set_point_max_lead_s"] / TS_S))

    def advance(self, now_s: float, command: float | None, theta_m: float) -> float:
        """One tick of the drive and the plant from θm [rad] (plant.readings())."""
        if command is not None:
            reset = self.drive.state == FAULT
            self.drive.command(now_s, command, not reset, reset, theta_m)  # enable, fault_reset
        set_point = self.drive.tick(now_s, theta_m)
        self.plant.step(set_point)
        self.gauge.advance(TS_S)
        return set_point


def simulate(cfg: dict[str, Any], scenario: Scenario,
             progress: Callable[[float], None] | None = None, inline_fit: bool = True,
             on_tick: Callable[[int, ControllerCore], None] | None = None,
             stop: Callable[[], bool] | None = None) -> SimResult:
    """Run ``scenario`` with configuration ``cfg`` (scenario overrides already applied).
    ``inline_fit=False`` leaves the delay fits to ``on_tick(k, core)``, which is called after
    each tick's controller step (as the bus controller runs them beside its loop). ``stop()``
    (polled every tick; None: never) true, or Ctrl-C, ends the run at that tick: the result
    holds what was simulated (``cut_short``)."""
    for i, event in enumerate(scenario.events):
        if event.kind not in SIL_EVENTS:
            raise ScenarioError(f"scenario {scenario.name}", f"events[{i}].kind", event.kind,
                                "needs the bus: use hil run (hil sim models "
                                + ", ".join(SIL_EVENTS) + ")")
    rig = _Rig(cfg)
    core = build_core(cfg, inline_fit=inline_fit)
    limiter = SetPointLimiter.from_config(cfg, TS_S)
    link = SimLink(cfg["link"], cfg["sil"]["first_tick"])
    gaps = TickGaps(core)
    stalls = HostStalls.from_config(cfg)
    n = round(scenario.duration_s / TS_S)
    reference = scenario.reference_samples(n, TS_S)
    rows: list[bytes] = []  # each tick's RECORDED values packed as doubles (ROW)
    step_ns = array("q", bytes(8 * n))
    pending = sorted(scenario.events, key=lambda e: e.at_s)
    log: list[dict[str, Any]] = []
    sensors, u = (0.0, 0.0), math.nan
    round_trip_s, payload_kg = link.nominal_round_trip_s, rig.plant.params.payload_kg
    # bound methods, looked up once: the loop below runs 500 times per simulated second
    record, row, clock = rows.append, ROW.pack, time.perf_counter_ns
    readings, encoder, gauge_amp = rig.plant.readings, rig.encoder.read, rig.gauge.read
    up, arrived, send, released = link.up, link.arrived, link.send, link.released
    before_step, limit, step, trace_row = gaps.before_step, limiter.limit, core.step, core.trace_row
    drive, push, take, advance = rig.drive, rig.set_points.push, rig.set_points.take, rig.advance
    plausible, ts_s = drive.plausible, TS_S
    holds = stalls.holds if stalls.active else None
    start = time.perf_counter()
    cut_short = False
    try:
        for k in range(n):
            if stop is not None and stop():
                cut_short = True
                break
            now = k * ts_s
            if pending and pending[0].at_s <= now + 1e-12:
                while pending and pending[0].at_s <= now + 1e-12:
                    log.append(_apply(pending.pop(0), k, rig, link))
                round_trip_s, payload_kg = link.nominal_round_trip_s, rig.plant.params.payload_kg
            theta_m, theta_t, gauge_torque = readings()  # after the events
            up(k, encoder(theta_m), gauge_amp(gauge_torque)[0])  # the sensors' readings
            r = reference[k]
            t0 = clock()
            for tick, encoder_rad, gauge in arrived(k):  # not θm: the drive's is this tick's
                if before_step(tick, r, encoder_rad, gauge):
                    sensors = (encoder_rad, gauge)
                    u = limit(tick, step(r, encoder_rad, gauge))
                    send(tick, u)
            step_ns[k] = clock() - t0
            if on_tick is not None:
                on_tick(k, core)
            if holds is None or not holds(k):
                for due_tick, set_point in released(k):
                    if plausible(due_tick, set_point, theta_m):
                        push(k, due_tick, set_point)
            applied = advance(now, take(k), theta_m)
            record(row(now, r, u, theta_m, *sensors, gauge_torque, theta_t, applied, *trace_row(),
                       round_trip_s, payload_kg, drive.state))
            if progress and k % 5000 == 0:
                progress(k / n)
    except KeyboardInterrupt:  # Ctrl-C: what was simulated so far is evaluated
        cut_short = True
    wall = time.perf_counter() - start
    return SimResult(scenario.name, _columns(rows, rig), list(core.lock_events), log,
                     np.frombuffer(step_ns, dtype=np.int64)[:len(rows)] / 1e3, wall,
                     restarts=list(core.restart_events), cfg=cfg, core=core, cut_short=cut_short,
                     safety={"saturated": limiter.saturated,
                             "implausible": rig.drive.envelope.implausible},
                     link={**link.summary(), "filled_ticks": gaps.filled,
                           "coasted_ticks": gaps.coasted})


def _columns(rows: list[bytes], rig: _Rig) -> dict[str, np.ndarray]:
    """The trace as COLUMNS arrays (plant truths derived from the recorded payload) from the
    ROW-packed ticks."""
    data = np.frombuffer(b"".join(rows), dtype=float).reshape(-1, len(RECORDED)).copy()
    out = {name: data[:, i] for i, name in enumerate(RECORDED)}
    p = rig.params
    out["omega_truth"] = p.omega_at(out["payload_kg"])
    out["k_truth"] = np.full(len(data), p.stiffness_nm_per_rad)
    out["mu_truth"] = np.full(len(data), p.mu_s)
    return out


def _apply(event: Event, k: int, rig: _Rig, link: SimLink) -> dict:
    """Apply a scenario event at tick ``k``: a link fault as the gateway does, a plant or sensor
    fault as the emulator does."""
    kind = EVENTS[event.kind]
    if kind.owner == GATEWAY:
        link.apply(kind.name, event.value, k)
    else:
        apply_plant_fault(rig.plant, rig.gauge, kind.name, event.value)
    return {"at_s": k * TS_S, "kind": event.kind, "value": event.value}
