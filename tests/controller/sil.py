"""Offline closed loop for the controller tests: ControllerCore + the real plant and sensors.

Timing as on the bus: the set point sent at tick k is applied by the drive over
[k+1+d, k+2+d)·Ts, d = round(τ_link/Ts): one transport tick plus the link delay line, held (ZOH).
The true round trip is therefore (1 + d)·Ts = 0.462 s for τ_link = 0.46 s; a ZOH-corrected fit
(estimator.input_hold = "zoh": FOH-fitted delay minus Ts/2) should return exactly that, and the
predictor then uses d* = round(τ̂/Ts) = 1 + d ticks. Sensors of tick k are read from the plant state
at k·Ts (no return delay). The reference is a sequence of quintic moves over 0.4 s.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from controller.core import ControllerCore
from emulator.plant import FlexibleLinkPlant, PlantParams
from emulator.sensors import Encoder, GaugeAmplifier
from protocol.timing import TS_S as TS
from rig import config

MOVE_S = 0.4  # quintic duration [s]
ROOT = Path(__file__).resolve().parents[2]


def load_cfg(**overrides: Any) -> dict[str, Any]:
    """hil.toml with ``section__key=value`` overrides (e.g. motor__coulomb_nm=0.0), validated."""
    cfg = config.load(ROOT / "hil.toml")
    for name, value in overrides.items():
        node = cfg
        *path, leaf = name.split("__")
        for part in path:
            node = node[part]
        node[leaf] = value
    config.validate(cfg)
    return cfg


def quintic(s: float) -> float:
    """Smooth 0 → 1 over s ∈ [0, 1] with zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


@dataclass(frozen=True)
class Scenario:
    """Moves (start [s], target [rad]), plant and link changes (time [s], value), sensors."""

    moves: tuple[tuple[float, float], ...]
    t_end_s: float
    tau_link_s: float = 0.46
    payload_changes: tuple[tuple[float, float], ...] = ()  # (t, payload [kg])
    delay_changes: tuple[tuple[float, float], ...] = ()  # (t, τ_link [s])
    gauge_offset_nm: float = 0.05
    gauge_noise_nm: float = 1e-3
    seed: int = 1
    overrides: tuple[tuple[str, Any], ...] = ()  # hil.toml overrides, see load_cfg

    def reference(self, t: float) -> float:
        """Operator tip reference r(t) [rad]."""
        r = 0.0
        for t0, target in self.moves:
            if t < t0:
                break
            r = r + (target - r) * quintic((t - t0) / MOVE_S)
        return r

    @property
    def change_times(self) -> list[float]:
        return sorted(t for t, _ in self.payload_changes + self.delay_changes)


@dataclass
class Run:
    """Per-tick traces of a closed-loop run and the core at its end."""

    scenario: Scenario
    cfg: dict[str, Any]
    core: ControllerCore
    t: np.ndarray
    r: np.ndarray
    tip: np.ndarray  # TRUE tip angle plant.theta_t [rad]
    theta_m: np.ndarray  # encoder [rad]
    u: np.ndarray  # set point sent [rad]
    pe_rms: np.ndarray  # supervisor's filtered prediction-error rms [rad]
    armed: np.ndarray  # prediction-error detector armed
    identifying: np.ndarray  # supervisor identifying after this tick
    omega_true: np.ndarray  # PlantParams.omega [rad/s]
    round_trip_s: np.ndarray  # (1 + d)·Ts [s]
    step_s: np.ndarray  # core.step durations [s] (timed runs only)

    @staticmethod
    def tick(t: float) -> int:
        return int(round(t / TS))


def simulate(cfg: dict[str, Any], sc: Scenario, timed: bool = False,
             inline_fit: bool = True, fit_latency_ticks: int | None = None,
             on_tick: Callable[[int, ControllerCore], None] | None = None) -> Run:
    """Run the closed loop of the module docstring for ``sc.t_end_s`` seconds; with
    ``inline_fit=False`` the due delay fits are run between two steps (same thread). With
    ``fit_latency_ticks`` = L they go through ``take_fit_job`` / ``apply_fit_result`` as in the bus
    process (controller.fitting): one job at a time, run and applied L ticks after it was taken
    (so it must work on its snapshot while the live estimator moves on). ``on_tick(k, core)`` is
    called after each step, before the fit handling."""
    plant = FlexibleLinkPlant(PlantParams.from_config(cfg), TS)
    enc = Encoder.from_config(cfg)
    gauge = GaugeAmplifier(sc.gauge_offset_nm, 0.0, sc.gauge_noise_nm,
                           cfg["gauge"]["saturation_nm"], sc.seed)
    offload = fit_latency_ticks is not None
    core = ControllerCore.from_config(cfg, TS, inline_fit=inline_fit and not offload)
    job: tuple[int, Callable[[], Any]] | None = None  # (apply tick, fit job)
    sup = core.supervisor
    n = int(round(sc.t_end_s / TS))
    line: deque[float] = deque([0.0] * (1 + round(sc.tau_link_s / TS)))
    payloads = {Run.tick(t): kg for t, kg in sc.payload_changes}
    delays = {Run.tick(t): tau for t, tau in sc.delay_changes}
    rec = {key: np.empty(n) for key in ("r", "tip", "th", "u", "pe", "w", "rt", "dt")}
    armed = np.zeros(n, dtype=bool)
    ident = np.zeros(n, dtype=bool)
    clock = time.perf_counter
    for k in range(n):
        if k in payloads:
            plant.set_payload(payloads[k])
        if k in delays:
            _set_delay(line, delays[k])
        r = sc.reference(k * TS)
        th = enc.read(plant.theta_m)
        g, _ = gauge.read(plant.gauge_torque)
        t0 = clock() if timed else 0.0
        u = core.step(r, th, g)
        if timed:
            rec["dt"][k] = clock() - t0
        if on_tick is not None:
            on_tick(k, core)
        if offload:
            if job is not None and k >= job[0]:
                sup.apply_fit_result(job[1]())
                job = None
            if job is None and sup.wants_fit:
                taken = sup.take_fit_job()
                if taken is not None:
                    job = (k + int(fit_latency_ticks or 0), taken)
        elif sup.wants_fit:
            sup.run_fit()
        line.append(u)
        rec["r"][k], rec["tip"][k], rec["th"][k], rec["u"][k] = r, plant.theta_t, th, u
        rec["pe"][k], armed[k], ident[k] = sup.pe_rms, sup.error_armed, sup.identifying
        rec["w"][k], rec["rt"][k] = plant.params.omega, (len(line) - 1) * TS
        plant.step(line.popleft())
    return Run(sc, cfg, core, np.arange(n) * TS, rec["r"], rec["tip"], rec["th"], rec["u"],
               rec["pe"], armed, ident, rec["w"], rec["rt"], rec["dt"] if timed else np.empty(0))


@cache
def cached_run(sc: Scenario) -> Run:
    """simulate() with hil.toml plus ``sc.overrides``, memoised across the test modules."""
    return simulate(load_cfg(**dict(sc.overrides)), sc)


def _set_delay(line: deque[float], tau_link_s: float) -> None:
    """Change the link delay: the drive holds the last set point over a lengthened gap."""
    target = 1 + round(tau_link_s / TS)
    while len(line) < target:
        line.appendleft(line[0])
    while len(line) > target:
        line.popleft()


def alternating(n: int, period_s: float = 12.0, amplitude: float = 0.5,
                first_s: float = 1.0) -> tuple[tuple[float, float], ...]:
    """n moves 0 → A → 0 → A …, one every period_s, the first at first_s."""
    return tuple((first_s + i * period_s, amplitude * ((i + 1) % 2)) for i in range(n))


@dataclass(frozen=True)
class MoveMetrics:
    """Figures of one move on the TRUE tip angle; times from the move start [s]."""

    start_s: float
    amplitude: float
    overshoot: float  # fraction of |amplitude|
    settling_s: float  # end of the last excursion outside ±5 % |amplitude|, from the move start
    tip_error_10s: float  # tip − target 10 s after the end of the quintic [rad] (nan: no data)
    arrival_s: float  # first tick at which the drive applies this move's set points
    onset_s: float  # motor motion onset found by the supervisor (nan: none)
    omega_lock_s: float  # ω lock after onset [s] (nan: no lock in this move)
    tau_lock_s: float
    omega_error: float  # ω̂/PlantParams.omega − 1 at the lock
    tau_error: float  # τ̂/round trip − 1 at the lock
    first_lock_tick: int | None


def move_metrics(run: Run) -> list[MoveMetrics]:
    """Per-move figures; a window ends at the next move or at the next plant/link change."""
    moves = run.scenario.moves
    bounds = [t for t, _ in moves[1:]] + run.scenario.change_times + [run.t[-1] + TS]
    out, prev = [], 0.0
    for t0, target in moves:
        k0 = run.tick(t0)
        k1 = run.tick(min(t for t in bounds if t > t0))
        out.append(_one_move(run, k0, k1, target - prev, target))
        prev = target
    return out


def _one_move(run: Run, k0: int, k1: int, amp: float, target: float) -> MoveMetrics:
    seg = run.tip[k0:k1]
    overshoot = float(((seg - target) * math.copysign(1.0, amp)).max()) / abs(amp)
    outside = np.flatnonzero(np.abs(seg - target) > 0.05 * abs(amp))
    settling = (outside[-1] + 1) * TS if outside.size else 0.0
    k10 = k0 + run.tick(MOVE_S + 10.0)
    e10 = float(run.tip[k10] - target) if k10 < k1 else math.nan
    locks = {ev["kind"]: ev for ev in run.core.lock_events if k0 <= ev["tick"] < k1}
    w_ev, t_ev = locks.get("omega"), locks.get("tau")
    onset = next((ev["onset_tick"] for ev in (w_ev, t_ev) if ev), None)
    first = min((ev["tick"] for ev in (w_ev, t_ev) if ev), default=None)
    return MoveMetrics(
        start_s=k0 * TS, amplitude=amp, overshoot=overshoot, settling_s=settling,
        tip_error_10s=e10, arrival_s=run.round_trip_s[k0],
        onset_s=math.nan if onset is None else (onset - k0) * TS,
        omega_lock_s=_after(w_ev, onset), tau_lock_s=_after(t_ev, onset),
        omega_error=w_ev["value"] / run.omega_true[w_ev["tick"]] - 1 if w_ev else math.nan,
        tau_error=t_ev["value"] / run.round_trip_s[t_ev["tick"]] - 1 if t_ev else math.nan,
        first_lock_tick=first,
    )


def _after(ev: dict[str, Any] | None, onset: int | None) -> float:
    return math.nan if ev is None or onset is None else (ev["tick"] - onset) * TS


def ptp(run: Run, t_a: float, t_b: float) -> float:
    """Peak-to-peak of the true tip over [t_a, t_b) [rad]."""
    return float(np.ptp(run.tip[run.tick(t_a):run.tick(t_b)]))


def describe(run: Run) -> str:
    """One line per move, for the test log (pytest -s) and the report."""
    lines = []
    for m in move_metrics(run):
        lines.append(
            f"t0={m.start_s:5.1f} A={m.amplitude:+.2f} overshoot={100 * m.overshoot:6.2f}% "
            f"settle={m.settling_s:6.3f}s e10={m.tip_error_10s:+.2e} onset={m.onset_s:.3f}s "
            f"w_lock={m.omega_lock_s:.3f}s ({100 * m.omega_error:+.3f}%) "
            f"tau_lock={m.tau_lock_s:.3f}s ({100 * m.tau_error:+.3f}%)")
    ev = [(e["reason"], round(e["tick"] * TS, 3)) for e in run.core.restart_events]
    lines.append(f"restarts {ev}")
    return "\n".join(lines)


# Scenarios shared by test_supervisor.py and test_core.py: 0.5 rad moves 0 → 0.5 → 0 …, rests of
# 11.6 s (≥ 10 s after each 0.4 s move), hil.toml plant (Coulomb friction on), χ = 0.05 N·m.
NOMINAL = Scenario(alternating(5), 61.0)
PAYLOAD = Scenario(alternating(5), 61.0, payload_changes=((20.0, 0.08),))  # 50 → 80 g at rest
DELAY_MID_REST = Scenario(alternating(5), 61.0, delay_changes=((20.0, 0.56),))
DELAY_BEFORE_MOVE = Scenario(alternating(5), 61.0, delay_changes=((24.8, 0.56),))
# moves 2 s apart (rests < supervisor.rest_s: no maneuver restart), payload change between two
CONTINUOUS = Scenario(
    ((1.0, 0.5),) + tuple((13.0 + 2.0 * i, 0.5 * (i % 2)) for i in range(9)), 41.0,
    payload_changes=((18.5, 0.08),))
FRICTIONLESS = (("motor__coulomb_nm", 0.0),)
