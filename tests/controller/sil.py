"""Closed-loop runs for the controller tests, on the project's one SIL loop (rig.runs.sil): the
real plant, sensors, drive, delay line and ControllerCore, with rig.scenario scenarios built here.

Timing is the bus run's: the set point sent at tick k is applied by the drive at tick k + 1 + d,
d = round(τ_link/Ts) (one transport tick plus the link delay), so the true round trip is
(1 + d)·Ts = 0.462 s for τ_link = 0.46 s (the trace's ``tau_truth``); a ZOH-corrected fit
(estimator.input_hold = "zoh") returns exactly that. Sensors of tick k are read from the plant
state at k·Ts (hil.toml: no return delay). Moves are quintic over MOVE_S.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from controller.core import ControllerCore
from protocol.timing import TS_S as TS
from rig import config
from rig.runs.sil import simulate as sil_simulate
from rig.scenario import Event, Move, Scenario
from tests.conftest import REPO

MOVE_S = 0.4  # quintic duration [s]
ROOT = REPO


def load_cfg(**overrides: Any) -> dict[str, Any]:
    """hil.toml with ``section__key=value`` overrides (e.g. motor__coulomb_nm=0.0), validated."""
    return config.load(ROOT / "hil.toml", [f"{name.replace('__', '.')}={_toml(value)}"
                                           for name, value in overrides.items()])


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f'"{value}"' if isinstance(value, str) else repr(value)


def scenario(moves: Sequence[tuple[float, float]], t_end_s: float,
             payload: Sequence[tuple[float, float]] = (),
             delay: Sequence[tuple[float, float]] = (), **overrides: Any) -> Scenario:
    """Quintic moves ((start [s], target [rad]), ...), payload changes ((t [s], kg), ...), forward
    delay jumps ((t [s], s), ...) and hil.toml overrides (``section__key=value``)."""
    events = sorted([Event(t, "payload", kg) for t, kg in payload]
                    + [Event(t, "delay", s) for t, s in delay], key=lambda e: e.at_s)
    return Scenario(name="controller-test", description="", duration_s=t_end_s,
                    overrides={k.replace("__", "."): v for k, v in overrides.items()},
                    compare={}, moves=tuple(Move(t, r, MOVE_S, "quintic") for t, r in moves),
                    events=tuple(events))


def variant(sc: Scenario, moves: int | None = None, t_end_s: float | None = None,
            **overrides: Any) -> Scenario:
    """``sc`` with its first ``moves`` moves, another duration and more hil.toml overrides."""
    extra = {k.replace("__", "."): v for k, v in overrides.items()}
    return replace(sc, moves=sc.moves if moves is None else sc.moves[:moves],
                   duration_s=sc.duration_s if t_end_s is None else t_end_s,
                   overrides={**sc.overrides, **extra})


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
    omega_true: np.ndarray  # PlantParams.omega at the payload of the tick [rad/s]
    round_trip_s: np.ndarray  # (1 + d)·Ts [s]
    step_s: np.ndarray  # core.step durations [s] (timed runs only)

    @staticmethod
    def tick(t: float) -> int:
        return int(round(t / TS))


def simulate(cfg: dict[str, Any], sc: Scenario, timed: bool = False,
             inline_fit: bool = True, fit_latency_ticks: int | None = None,
             on_tick: Callable[[int, ControllerCore], None] | None = None) -> Run:
    """Run ``sc`` on ``cfg`` (``sc``'s overrides applied) in the SIL loop. With
    ``inline_fit=False`` the due delay fits run between two steps (same thread); with
    ``fit_latency_ticks`` = L they go through ``take_fit_job`` / ``apply_fit_result`` as in the
    bus process (controller.fitting): one job at a time, applied L ticks after it was taken (so
    it works on its snapshot while the live estimator moves on). ``on_tick(k, core)`` is called
    after each step, before the fit handling."""
    offload = fit_latency_ticks is not None
    n = round(sc.duration_s / TS)
    pe, armed = np.empty(n), np.zeros(n, dtype=bool)
    job: list[tuple[int, Callable[[], Any]]] = []  # (apply tick, fit job)

    def tick(k: int, core: ControllerCore) -> None:
        sup = core.supervisor
        if on_tick is not None:
            on_tick(k, core)
        if offload:
            if job and k >= job[0][0]:
                sup.apply_fit_result(job.pop()[1]())
            if not job and sup.wants_fit and (taken := sup.take_fit_job()) is not None:
                job.append((k + int(fit_latency_ticks or 0), taken))
        elif not inline_fit and sup.wants_fit:
            sup.run_fit()
        pe[k], armed[k] = sup.pe_rms, sup.error_armed

    cfg = sc.config(cfg)
    result = sil_simulate(cfg, sc, inline_fit=inline_fit and not offload, on_tick=tick)
    tr = result.trace
    assert result.core is not None
    return Run(sc, cfg, result.core, tr["t_s"], tr["reference_rad"], tr["theta_t_rad"],
               tr["encoder_rad"], tr["theta_m_ref_sent_rad"], pe, armed,
               tr["identifying"].astype(bool), tr["omega_truth"], tr["tau_truth"],
               result.step_us * 1e-6 if timed else np.empty(0))


_runs: dict[str, Run] = {}


def cached_run(sc: Scenario) -> Run:
    """simulate() with hil.toml and ``sc``'s overrides, memoised across the test modules."""
    key = repr(sc)
    if key not in _runs:
        _runs[key] = simulate(load_cfg(), sc)
    return _runs[key]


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
    bounds = ([m.at_s for m in moves[1:]] + [e.at_s for e in run.scenario.events]
              + [run.t[-1] + TS])
    out, prev = [], 0.0
    for move in moves:
        k0 = run.tick(move.at_s)
        k1 = run.tick(min(t for t in bounds if t > move.at_s))
        out.append(_one_move(run, k0, k1, move.to_rad - prev, move.to_rad))
        prev = move.to_rad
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


# Scenarios shared by the supervisor and core tests: 0.5 rad moves 0 → 0.5 → 0 …, rests of
# 11.6 s (≥ 10 s after each 0.4 s move), hil.toml plant (Coulomb friction on), χ = 0.05 N·m.
NOMINAL = scenario(alternating(5), 61.0)
PAYLOAD = scenario(alternating(5), 61.0, payload=((20.0, 0.08),))  # 50 → 80 g at rest
DELAY_MID_REST = scenario(alternating(5), 61.0, delay=((20.0, 0.56),))
DELAY_BEFORE_MOVE = scenario(alternating(5), 61.0, delay=((24.8, 0.56),))
# moves 2 s apart (rests < supervisor.rest_s: no maneuver restart), payload change between two
CONTINUOUS = scenario(((1.0, 0.5),) + tuple((13.0 + 2.0 * i, 0.5 * (i % 2)) for i in range(9)),
                      41.0, payload=((18.5, 0.08),))
FRICTIONLESS = {"motor__coulomb_nm": 0.0}
