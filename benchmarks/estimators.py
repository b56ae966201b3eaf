"""Benchmark of the ω and τ estimators against peer methods on seeded emulator-plant traces.

Run: ``.venv/bin/python benchmarks/estimators.py [--seeds N] [--quick]`` (a benchmark, not a test).

Traces (identical for every method). θm* is a quintic move of 0.5 rad over 0.4 s starting at
t = 0.2 s, sampled at Ts = 2 ms. The drive receives it through an integer dead time of τ = 0.46 s
(230 ticks) and holds each set point over its tick (ZOH), as the rig does. The plant is the
emulator's :class:`FlexibleLinkPlant`: drive 2-DOF PID + motor with Coulomb friction + link. Sensors
come from ``emulator.sensors``: the encoder floors to 7e-5 rad, and the gauge adds χ = 0.05 N·m and
white noise of 0, 1, 2 and 5 % of the rms of the true gauge torque over the whole noise-free trace.
Seed s gives the same noise sequence at every level. Motor onset is the first
|θm − θm(0)| > onset_threshold_lsb LSB (hil.toml). All times in the tables are measured from onset.

ω methods. "model" truth is PlantParams.omega = sqrt(k/(m l²)). "ring" truth is the frequency at
which the gauge actually rings. The drive holds the motor only approximately (the linearised
coupled loop has its mode at a different frequency, printed), so the ring truth is measured on a
30 s noise-free trace (8 s with --quick) from the rising zero crossings of Γ after the move.
Friction keeps the motor stuck most of the time, so in practice the two truths agree closely.

* alg2+sent: estimator 2 (MATH §4) started at onset, with the ω sentinel, run through
  ``controller.identify.identify`` exactly as the CLI runs it. Raw ŵ until the lock, then the
  latched value.
* alg2 nostop: the same estimator left running, with no sentinel and a window growing to 2.5 s.
* SVF-LS: continuous-time LS with state-variable filters F = (λ/(s+λ))⁴, λ = SVF_LAMBDA, FOH
  discretisation. Regression F·s²Γ̃ = −w²·FΓ̃ + k·F·s²θ̃ + d·f(t) + c·F[1](t), where θ̃ and Γ̃ are
  the signals minus their value at onset. f is F's impulse response (it absorbs the derivative
  initial conditions) and F[1] its step response (offset χ plus the first sample). Recursive
  (cumulative Gram) LS from onset, solved every sample with column scaling. λ = 30 rad/s was the
  best of {15, 20, 30, 45, 60} on 4 seeds of these traces (SVF-LS is tuned on them; alg2 is not).
* FFT peak: the gauge from onset to now, minus its mean, Hann window, zero-padded to FFT_LEN.
  Peak of |X| in [3, 60] rad/s with parabolic interpolation of log|X|, recomputed every sample.

τ methods. The truth is 0.46 s in the ZOH convention: the set point applied over
[kTs, (k+1)Ts) is θm*[k − 230]. The sampled response therefore lags the FOH-interpolated θm*
by τ + Ts/2, and every method removes that Ts/2.

* OE+sent: the exact-delay output-error fit (MATH §3, input_hold = "zoh") with the τ sentinel, via
  ``identify``. Raw τ̂ until the lock, then the latched value.
* xcorr: argmax over lags in [0, tau_max] of scipy.signal.correlate(Δθm, Δθm*) (increments)
  over the window from the trace start to now, with parabolic sub-sample interpolation. It measures
  τ + Ts/2 plus the group delay of M(s). We report τ̂ = lag − 2μ0 − Ts/2 with the prior μ0 =
  smith.mu0_s: this method cannot separate τ from μ.
* Padé: the corrected 4-parameter estimator 1 (MATH §3) from the trace start, fitted every
  fit_every_ticks (the latest fit is held between fits).

Metrics, per method and noise level: times as median/max over seeds, errors as the signed
median / max |e| over seeds:
* t<1 %, t<0.1 %: the first time after onset from which |error| stays below the bound until
  onset + 2.5 s. ">2.5" means it is not below the bound at the end of the window.
* lock: the sentinel's lock time, and the error at the lock. Peers are given their error at
  the same instant (the alg2 lock for ω, the OE lock for τ). Every method also at onset + 1 s.
The τ methods do not see the gauge, so a τ method whose rows agree at every level is printed
once. Context lines: the OE residual at its lock against the residual at the true (τ, μ), and the
same noise-free trace with motor.coulomb_nm = 0 (the linear plant of MATH §1).

Compute cost. ``controller.core.ControllerCore`` is timed if it imports, assuming
``from_config(cfg)`` and ``step(r, θm, Γ̂) -> θm*``. The components are always timed over a
closed-loop replay through the plant and the dead time: SmithPredictor.step, the estimator-2
update with its sentinel, and the exact-delay update with its sentinel, with retunes on lock.
Median and p99 are given over all ticks and over the ticks that run estimator 2, against the 2 ms
budget, with and without the exact-delay fits (O(N), one every fit_every_ticks until the τ lock).
The fits' own median and max cost are printed too.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from controller.estimator_delay import (
    PadeDelayEstimator,
    make_delay_estimator,
    simulate_delayed_motor,
)
from controller.estimator_frequency import FrequencyEstimator
from controller.identify import IdentifySettings, identify, motion_onset
from controller.smith import SmithPredictor
from controller.tuning import TuningRule
from emulator.plant import FlexibleLinkPlant, PlantParams, _systems, drive_gains
from emulator.sensors import Encoder, GaugeAmplifier
from protocol.timing import TS_S
from rig import config

ROOT = Path(__file__).resolve().parents[1]
TAU_TRUE_S = 0.46
MOVE_RAD, MOVE_S, MOVE_START_S = 0.5, 0.4, 0.2
WINDOW_S = 2.5
TRACE_S = 3.5
CHI_NM = 0.05
ENCODER_LSB_RAD = 7e-5
NOISE_LEVELS = (0.0, 0.01, 0.02, 0.05)
SVF_LAMBDA = 30.0  # rad/s, ≈ 2.6·ω
FFT_LEN = 16384
FFT_BAND = (3.0, 60.0)  # rad/s
RING_TRACE_S = 30.0


def quintic(t: np.ndarray) -> np.ndarray:
    """θm*(t) [rad]: 0.5 rad quintic over 0.4 s from t = 0.2 s."""
    s = np.clip((t - MOVE_START_S) / MOVE_S, 0.0, 1.0)
    return MOVE_RAD * s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


@dataclass(frozen=True)
class Trace:
    """One sampled trace; t [s], ref = θm* [rad], theta_m = encoder [rad], gauge = Γ̂ [N·m]."""

    t: np.ndarray
    ref: np.ndarray
    theta_m: np.ndarray
    gauge: np.ndarray
    onset: int
    noise: float
    seed: int


def simulate(params: PlantParams, duration_s: float) -> tuple[np.ndarray, ...]:
    """Open loop through the dead time: (t, θm*, true θm, true Γ) sampled at each tick start."""
    n = int(round(duration_s / TS_S))
    d = int(round(TAU_TRUE_S / TS_S))
    t = np.arange(n) * TS_S
    ref = quintic(t)
    plant = FlexibleLinkPlant(params, TS_S)
    plant.reset()
    theta, gamma = np.empty(n), np.empty(n)
    for j in range(n):
        theta[j], gamma[j] = plant.theta_m, plant.gauge_torque
        plant.step(float(ref[j - d]) if j >= d else 0.0)
    return t, ref, theta, gamma


def make_traces(cfg: dict[str, Any], seeds: int, levels: Sequence[float]) -> list[Trace]:
    """Sensor traces of one plant run for every (noise level, seed)."""
    t, ref, theta, gamma = simulate(PlantParams.from_config(cfg), TRACE_S)
    enc = Encoder(ENCODER_LSB_RAD)
    theta_m = np.array([enc.read(float(x)) for x in theta])
    rms = float(np.sqrt(np.mean(gamma**2)))
    onset = motion_onset(theta_m, cfg["estimator"]["onset_threshold_lsb"] * ENCODER_LSB_RAD)
    assert onset is not None and t[onset] + WINDOW_S < t[-1]
    traces = []
    for level in levels:
        for seed in range(1, seeds + 1):
            amp = GaugeAmplifier(CHI_NM, 0.0, level * rms, cfg["gauge"]["saturation_nm"], seed)
            gauge = np.array([amp.read(float(g))[0] for g in gamma])
            traces.append(Trace(t, ref, theta_m, gauge, onset, level, seed))
    return traces


def rising_crossing_rate(t: np.ndarray, x: np.ndarray) -> float:
    """Mean frequency [rad/s] from the rising zero crossings of x − mean (robust to a DC shift)."""
    x = x - x.mean()
    i = np.flatnonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))
    tc = t[i] - x[i] * TS_S / (x[i + 1] - x[i])
    return 2.0 * math.pi * (len(tc) - 1) / (tc[-1] - tc[0])


def ring_truth(cfg: dict[str, Any], duration_s: float) -> tuple[float, float, float]:
    """(ring frequency of the true Γ from the end of the move to ``duration_s``, the same within
    onset + [0.5, 2.5] s, the linearised unstuck servo + link mode) [rad/s]."""
    params = PlantParams.from_config(cfg)
    t, _, theta, gamma = simulate(params, duration_s)
    onset = t[np.flatnonzero(np.abs(theta) > 1e-6)[0]]
    late = t >= onset + MOVE_S + 0.1
    win = (t >= onset + 0.5) & (t <= onset + WINDOW_S)
    a, _ = _systems(params, drive_gains(params))["closed"]
    mode = float(np.max(np.abs(np.linalg.eigvals(a).imag)))
    return (rising_crossing_rate(t[late], gamma[late]),
            rising_crossing_rate(t[win], gamma[win]), mode)


# ------------------------------------------------------------------------------------------ runs


@dataclass
class Run:
    """Estimate available at each sample (nan = none) and the sentinel lock, if any."""

    est: np.ndarray
    lock: int | None = None


def held(hist: np.ndarray, lock: int | None) -> np.ndarray:
    """Raw history until the lock, the locked value afterwards."""
    est = hist.copy()
    if lock is not None:
        est[lock + 1:] = hist[lock]
    return est


def run_identify(tr: Trace, settings: IdentifySettings) -> tuple[Run, Run, list[float]]:
    """(alg2+sentinel ω, OE+sentinel τ, OE fit durations [s]) via controller.identify."""
    res = identify(tr.t, tr.ref, tr.theta_m, tr.gauge, settings)
    h = res["history"]
    runs = []
    for key, valid in (("omega", "omega_valid"), ("tau", "tau_valid")):
        raw = np.where(h[valid], h[key], np.nan)
        at = res[key]["converged_at"]
        lock = None if at is None else int(round(at / TS_S))
        if lock is not None:
            raw[lock] = res[key]["value"]
        runs.append(Run(held(raw, lock), lock))
    return runs[0], runs[1], res["fit_cost_s"]


def run_alg2_nostop(tr: Trace, cond_max: float) -> Run:
    """Estimator 2 from onset to the end, no sentinel."""
    est = np.full(len(tr.t), np.nan)
    freq = FrequencyEstimator(TS_S, cond_max)
    for i in range(tr.onset, len(tr.t)):
        e = freq.update(float(tr.theta_m[i]), float(tr.gauge[i]))
        if e.valid:
            est[i] = e.omega
    return Run(est)


def _svf_filter(order_s: int, lam: float, u: np.ndarray) -> np.ndarray:
    """λ⁴·s^order_s/(s+λ)⁴ applied to u (FOH discretisation, zero initial state)."""
    num = np.zeros(order_s + 1)
    num[0] = lam**4
    den = np.poly([-lam] * 4)
    b, a, _ = signal.cont2discrete((num, den), TS_S, method="foh")
    return signal.lfilter(np.ravel(b), a, u)


def run_svf(tr: Trace, lam: float = SVF_LAMBDA, cond_max: float = 1e13) -> Run:
    """Continuous-time recursive LS with 4th-order state-variable filters from onset."""
    i0 = tr.onset
    x = tr.theta_m[i0:] - tr.theta_m[i0]
    g = tr.gauge[i0:] - tr.gauge[i0]
    tl = np.arange(len(x)) * TS_S
    lt = lam * tl
    impulse = lam**4 * tl**3 * np.exp(-lt) / 6.0
    step = 1.0 - np.exp(-lt) * (1.0 + lt + lt**2 / 2.0 + lt**3 / 6.0)
    phi = np.column_stack([-_svf_filter(0, lam, g), _svf_filter(2, lam, x), impulse, step])
    y = _svf_filter(2, lam, g)
    gram = np.cumsum(phi[:, :, None] * phi[:, None, :], axis=0)
    rhs = np.cumsum(phi * y[:, None], axis=0)
    est = np.full(len(tr.t), np.nan)
    d = np.sqrt(np.einsum("nii->ni", gram))
    ok = np.all(d > 0.0, axis=1)
    ok[:8] = False
    gs = gram[ok] / (d[ok, :, None] * d[ok, None, :])
    ev = np.linalg.eigvalsh(gs)
    sol = np.linalg.solve(gs, (rhs[ok] / d[ok])[:, :, None])[:, :, 0] / d[ok]
    w2 = sol[:, 0]
    good = (ev[:, 0] > 0.0) & (ev[:, -1] < cond_max * ev[:, 0]) & (w2 > 0.0)
    idx = np.flatnonzero(ok) + i0
    est[idx[good]] = np.sqrt(w2[good])
    return Run(est)


def run_fft(tr: Trace) -> Run:
    """Interpolated FFT peak of the gauge over the growing window from onset."""
    est = np.full(len(tr.t), np.nan)
    w = 2.0 * np.pi * np.fft.rfftfreq(FFT_LEN, TS_S)
    band = np.flatnonzero((w >= FFT_BAND[0]) & (w <= FFT_BAND[1]))
    dw = w[1] - w[0]
    for i in range(tr.onset + 8, len(tr.t)):
        seg = tr.gauge[tr.onset:i + 1]
        seg = (seg - seg.mean()) * np.hanning(len(seg))
        mag = np.log(np.abs(np.fft.rfft(seg, FFT_LEN))[band] + 1e-300)
        k = int(np.argmax(mag))
        if 0 < k < len(band) - 1:
            ym, y0, yp = mag[k - 1], mag[k], mag[k + 1]
            den = ym - 2.0 * y0 + yp
            frac = 0.5 * (ym - yp) / den if den < 0.0 else 0.0
            est[i] = w[band[k]] + frac * dw
    return Run(est)


def run_xcorr(tr: Trace, tau_max: float, mu0: float) -> Run:
    """Cross-correlation delay of the increments over the growing window (τ̂ = lag − 2μ0 − Ts/2)."""
    est = np.full(len(tr.t), np.nan)
    du, dy = np.diff(tr.ref), np.diff(tr.theta_m)
    kmax = int(round(tau_max / TS_S))
    for i in range(tr.onset, len(tr.t)):
        n = i  # increments up to sample i
        r = signal.correlate(dy[:n], du[:n], mode="full", method="fft")
        lags = signal.correlation_lags(n, n, mode="full")
        sel = (lags >= 0) & (lags <= kmax)
        rs, ls = r[sel], lags[sel]
        k = int(np.argmax(rs))
        frac = 0.0
        if 0 < k < len(rs) - 1:
            den = rs[k - 1] - 2.0 * rs[k] + rs[k + 1]
            frac = 0.5 * (rs[k - 1] - rs[k + 1]) / den if den < 0.0 else 0.0
        est[i] = (ls[k] + frac) * TS_S - 2.0 * mu0 - 0.5 * TS_S
    return Run(est)


def run_pade(tr: Trace, cond_max: float, onset_rad: float, every: int) -> Run:
    """Corrected estimator 1 from the trace start, fitted every ``every`` ticks, held between."""
    est = np.full(len(tr.t), np.nan)
    pade = PadeDelayEstimator(TS_S, cond_max, onset_rad)
    last = math.nan
    for i in range(len(tr.t)):
        pade.update(float(tr.ref[i]), float(tr.theta_m[i]))
        if i % every == 0:
            e = pade.fit()
            last = e.tau if e.valid else math.nan
        est[i] = last
    return Run(est)


# --------------------------------------------------------------------------------------- metrics


@dataclass
class Metrics:
    """Per-trace figures: times from onset [s] (inf = never), signed relative errors (nan: none)."""

    t1: float
    t01: float
    lock_s: float
    e_lock: float
    e_1s: float


def time_below(err: np.ndarray, bound: float) -> float:
    """First time (from the window start) after which |err| < bound to the end; inf if never."""
    bad = ~(np.abs(err) < bound)
    if bad[-1]:
        return math.inf
    idx = np.flatnonzero(bad)
    return 0.0 if idx.size == 0 else (int(idx[-1]) + 1) * TS_S


def metrics(run: Run, truth: float, onset: int, ref_lock: int | None) -> Metrics:
    """Metrics of one run; peers without a lock are compared at ``ref_lock``."""
    n_win = int(round(WINDOW_S / TS_S)) + 1
    err = run.est / truth - 1.0
    at = run.lock if run.lock is not None else ref_lock
    lock_s = math.nan if run.lock is None else (run.lock - onset) * TS_S
    win = err[onset:onset + n_win]
    return Metrics(time_below(win, 1e-2), time_below(win, 1e-3), lock_s,
                   math.nan if at is None else float(err[at]),
                   float(err[onset + int(round(1.0 / TS_S))]))


def _times(values: Sequence[float]) -> tuple[float, float]:
    """(median, max) of times; nan when none, inf counts as never."""
    a = np.asarray(values, dtype=float)
    if np.isnan(a).all():
        return math.nan, math.nan
    a = np.where(np.isnan(a), np.inf, a)
    return float(np.median(a)), float(np.max(a))


def _errors(values: Sequence[float]) -> tuple[float, float]:
    """(signed median, max |e|) of errors; a missing estimate counts as an infinite error."""
    a = np.asarray(values, dtype=float)
    if np.isnan(a).all():
        return math.nan, math.nan
    a = np.where(np.isnan(a), np.inf, a)
    return float(np.median(a)), float(np.max(np.abs(a)))


def _ft(x: float) -> str:
    return "  -  " if math.isnan(x) else " >2.5" if math.isinf(x) else f"{x:5.3f}"


def _fe(x: float, signed: bool = True) -> str:
    if math.isnan(x):
        return "   -  " if signed else "  -  "
    if math.isinf(x):
        return "  none" if signed else " none"
    v = 100.0 * x
    if signed:
        return f"{v:+6.3f}" if abs(v) < 10 else f"{v:+6.1f}"
    return f"{v:5.3f}" if abs(v) < 10 else f"{v:5.1f}"


HEADER = (f"{'method':<11} {'noise':>5} | {'t<1% med/max':>11} | {'t<0.1% med/max':>14} | "
          f"{'lock':>5} | {'e@lock % med/|max|':>18} | {'e@1s % med/|max|':>16}")


def table_rows(name: str, per_level: dict[float, list[Metrics]]) -> list[str]:
    """One row per noise level: medians (signed for errors) and maxima over seeds."""
    rows = []
    for level, ms in per_level.items():
        t1, t01 = _times([m.t1 for m in ms]), _times([m.t01 for m in ms])
        lk = _times([m.lock_s for m in ms])[0]
        el, e1 = _errors([m.e_lock for m in ms]), _errors([m.e_1s for m in ms])
        rows.append(
            f"{name:<11} {100 * level:4.0f}% | {_ft(t1[0])}/{_ft(t1[1])} | "
            f"{_ft(t01[0])}/{_ft(t01[1]):<8} | {_ft(lk)} | "
            f"{_fe(el[0])}/{_fe(el[1], False):<11} | {_fe(e1[0])}/{_fe(e1[1], False)}"
        )
    return rows


def ring_rows(res: dict[str, dict[float, list[tuple[Run, int | None]]]], truth: float,
              onset: int) -> list[str]:
    """Compact block vs the ring truth: per level, median t<0.1 %, e@lock, e@1s."""
    levels = list(next(iter(res.values())))
    head = f"{'method':<11} | " + " | ".join(
        f"{100 * lv:2.0f}%: t<.1%  e@lock   e@1s" for lv in levels)
    rows = [head, "-" * len(head)]
    for name, per in res.items():
        cells = []
        for lv in levels:
            ms = [metrics(run, truth, onset, rl) for run, rl in per[lv]]
            cells.append(f"    {_ft(_times([m.t01 for m in ms])[0])} "
                         f"{_fe(_errors([m.e_lock for m in ms])[0])} "
                         f"{_fe(_errors([m.e_1s for m in ms])[0])}")
        rows.append(f"{name:<11} | " + " | ".join(cells))
    return rows


# ------------------------------------------------------------------------------------ compute


def _percentiles_us(samples_ns: Sequence[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns, dtype=float) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


Timing = tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]


def _replay_rig(cfg: dict[str, Any], ticks: int
                ) -> tuple[FlexibleLinkPlant, Encoder, GaugeAmplifier, np.ndarray, list[float]]:
    """What the closed-loop timing replays run against: the plant (at rest), encoder, gauge
    amplifier, the quintic reference over ``ticks`` and the link's delay line of TAU_TRUE_S."""
    plant = FlexibleLinkPlant(PlantParams.from_config(cfg), TS_S)
    plant.reset()
    enc, amp = Encoder(ENCODER_LSB_RAD), GaugeAmplifier(CHI_NM, 0.0, 1e-3, 2.0, 7)
    return plant, enc, amp, quintic(np.arange(ticks) * TS_S), [0.0] * round(TAU_TRUE_S / TS_S)


def time_core(cfg: dict[str, Any], ticks: int) -> tuple[Timing | None, str]:
    """ControllerCore over a closed-loop replay: (per-tick ns excluding fits, including fits,
    mask of the identifying ticks, fit durations [s]) and a note; None if not usable.

    Assumed API: ``ControllerCore.from_config(cfg, inline_fit=False)``, ``step(r, θm, Γ̂) -> θm*``,
    ``supervisor.wants_fit`` / ``supervisor.run_fit()`` / ``supervisor.identifying``.
    """
    try:
        from controller.core import ControllerCore  # type: ignore[import-not-found]
    except ImportError as err:
        return None, f"controller.core not importable ({err})"
    try:
        core = ControllerCore.from_config(cfg, inline_fit=False)
        step: Callable[..., Any] = core.step
        sup = core.supervisor
        plant, enc, amp, r, line = _replay_rig(cfg, ticks)
        excl: list[int] = []
        incl: list[int] = []
        busy: list[bool] = []
        fits: list[float] = []
        for j in range(ticks):
            th, ga = enc.read(plant.theta_m), amp.read(plant.gauge_torque)[0]
            t0 = time.perf_counter_ns()
            u = step(float(r[j]), th, ga)
            t1 = time.perf_counter_ns()
            busy.append(bool(sup.identifying))
            due = bool(sup.wants_fit)
            if due:
                sup.run_fit()
            t2 = time.perf_counter_ns()
            excl.append(t1 - t0)
            incl.append(t2 - t0)
            if due:
                fits.append((t2 - t1) * 1e-9)
            line.append(float(u))
            plant.step(line[j])
    except (AttributeError, TypeError, ValueError) as err:
        return None, f"ControllerCore API not as assumed ({type(err).__name__}: {err})"
    return (np.array(excl), np.array(incl), np.array(busy), fits), "ControllerCore"


def print_timing(title: str, timing: Timing, busy_label: str, fit_every: int) -> None:
    """Median/p99 per tick against the budget, over all ticks and the busy ones, and fit cost."""
    excl, incl, busy, fits = timing
    print(f"{title}, {len(excl)} ticks, budget {TS_S * 1e6:.0f} us:")
    for label, mask in (("all ticks", np.ones_like(busy)), (busy_label, busy)):
        if not mask.any():
            continue
        (m1, p1), (m2, p2) = _percentiles_us(excl[mask]), _percentiles_us(incl[mask])
        print(f"  {label:<17} ({int(mask.sum()):4d}): excl. fits median {m1:6.1f} us, p99 "
              f"{p1:6.1f} us; incl. fits median {m2:6.1f} us, p99 {p2:7.1f} us")
    if fits:
        f = np.asarray(fits) * 1e3
        print(f"  exact-delay fit: median {np.median(f):.2f} ms, max {np.max(f):.2f} ms over "
              f"{len(f)} fits (one every {fit_every} ticks until the lock)")


def time_fallback(
    cfg: dict[str, Any], ticks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """Per-tick ns excluding fits, including fits, mask of the ticks that ran estimator 2, and
    the fit durations [s]: SmithPredictor.step + estimator 2 (+ sentinel) + exact-delay update
    (+ sentinel) + retune on lock."""
    s = IdentifySettings.from_config(cfg)
    smith = SmithPredictor.from_config(cfg, TS_S)
    rule = TuningRule.from_config(cfg)
    freq = FrequencyEstimator(TS_S, s.cond_max)
    delay = make_delay_estimator(
        s.delay_method, TS_S, s.onset_threshold_rad, tau_max=s.tau_max_s, mu0=s.mu0_s,
        cond_max=s.cond_max, input_hold=s.input_hold,
        noise_std_rad=s.encoder_lsb_rad / math.sqrt(12.0))
    sw, st = s.omega_sentinel.build(), s.tau_sentinel.build()
    plant, enc, amp, r, line = _replay_rig(cfg, ticks)
    th0 = enc.read(plant.theta_m)
    started = False
    omega, tau, mu, k = (float(cfg["smith"][key]) for key in
                         ("omega0_rad_s", "tau0_s", "mu0_s", "k0_nm_per_rad"))
    excl: list[int] = []
    incl: list[int] = []
    busy: list[bool] = []
    for j in range(ticks):
        th, ga = enc.read(plant.theta_m), amp.read(plant.gauge_torque)[0]
        t0 = time.perf_counter_ns()
        u = smith.step(float(r[j]), th, ga)
        retune = False
        started = started or abs(th - th0) > s.onset_threshold_rad
        busy.append(started and not sw.converged)
        if busy[-1]:
            fe = freq.update(th, ga)
            if sw.update(fe.omega, fe.valid).converged:
                omega, k, retune = fe.omega, fe.k, True
        t_fit = 0
        if not st.converged:
            delay.update(u, th)
            if j % s.fit_every_ticks == 0:
                tf = time.perf_counter_ns()
                de = delay.fit()
                t_fit = time.perf_counter_ns() - tf
            else:
                de = delay.last
            if st.update(de.tau, de.valid).converged:
                tau, mu, retune = de.tau, de.mu, True
        if retune:
            alpha, kd, _ = rule.gains(omega)
            smith.retune(omega, tau, mu, kd, alpha, k)
        dt = time.perf_counter_ns() - t0
        incl.append(dt)
        excl.append(dt - t_fit)
        line.append(u)
        plant.step(line[j])
    return np.array(excl), np.array(incl), np.array(busy), list(delay.fit_durations_s)


# ----------------------------------------------------------------------------------------- main

Results = dict[str, dict[float, list[tuple[Run, int | None]]]]


def sanity_lines(cfg: dict[str, Any], settings: IdentifySettings, tr: Trace) -> list[str]:
    """Context for the τ block: the OE on the friction-free plant, and OE residuals."""
    frictionless = {**cfg, "motor": {**cfg["motor"], "coulomb_nm": 0.0}}
    lin = make_traces(frictionless, 1, (0.0,))[0]
    w_run, d_run, _ = run_identify(lin, settings)
    u, y = tr.ref - tr.ref[0], tr.theta_m - tr.theta_m[0]
    oe = identify(tr.t, tr.ref, tr.theta_m, tr.gauge, settings)
    tau_hat, mu_hat = oe["tau"]["value"], oe["mu"]["value"]

    def rel(tau: float, mu: float) -> float:
        r = simulate_delayed_motor(u, tau + 0.5 * TS_S, mu, TS_S) - y
        return 100.0 * math.sqrt(float(r @ r) / float(y @ y))

    mu_true = cfg["drive"]["mu_s"]
    out = [f"context (noise-free): OE lock tau={tau_hat:.4f} mu={mu_hat:.4f}; OE residual "
           f"{rel(tau_hat, mu_hat):.2f} % of |theta_m| there vs {rel(TAU_TRUE_S, mu_true):.2f} % "
           f"at the true (tau, mu) = ({TAU_TRUE_S}, {mu_true})"]
    if d_run.lock is not None and w_run.lock is not None:
        out.append(
            f"context, same trace with motor.coulomb_nm = 0: onset {lin.t[lin.onset]:.3f} s; "
            f"OE tau={d_run.est[d_run.lock]:.5f} "
            f"({100 * (d_run.est[d_run.lock] / TAU_TRUE_S - 1):+.3f} %) locked at "
            f"{(d_run.lock - lin.onset) * TS_S:.3f} s; alg2 omega "
            f"{100 * (w_run.est[w_run.lock] / PlantParams.from_config(cfg).omega - 1):+.3f} % "
            f"at {(w_run.lock - lin.onset) * TS_S:.3f} s")
    return out


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8, help="noise seeds per level (default 8)")
    ap.add_argument("--quick", action="store_true",
                    help="1 seed, noise 0 and 5 %%, short ring and timing runs (smoke run)")
    args = ap.parse_args(argv)
    seeds = 1 if args.quick else max(1, args.seeds)
    levels = (0.0, 0.05) if args.quick else NOISE_LEVELS
    ring_s = 8.0 if args.quick else RING_TRACE_S
    cfg = config.load(ROOT / "hil.toml")
    settings = IdentifySettings.from_config(cfg)
    omega_model = PlantParams.from_config(cfg).omega
    omega_ring, omega_win, omega_lin = ring_truth(cfg, ring_s)
    traces = make_traces(cfg, seeds, levels)
    onset = traces[0].onset

    w_names = ("alg2+sent", "alg2 nostop", "SVF-LS", "FFT peak")
    d_names = ("OE+sent", "xcorr", "Pade")
    w_res: Results = {m: {lv: [] for lv in levels} for m in w_names}
    d_res: Results = {m: {lv: [] for lv in levels} for m in d_names}
    fit_cost: list[float] = []
    for tr in traces:
        w_alg, d_oe, fits = run_identify(tr, settings)
        fit_cost += fits
        w_runs = (w_alg, run_alg2_nostop(tr, settings.cond_max), run_svf(tr), run_fft(tr))
        d_runs = (d_oe, run_xcorr(tr, settings.tau_max_s, settings.mu0_s),
                  run_pade(tr, settings.cond_max, settings.onset_threshold_rad,
                           settings.fit_every_ticks))
        for name, run in zip(w_names, w_runs, strict=True):
            w_res[name][tr.noise].append((run, w_alg.lock))
        for name, run in zip(d_names, d_runs, strict=True):
            d_res[name][tr.noise].append((run, d_oe.lock))

    def block(title: str, res: Results, truth: float, collapse: bool = False) -> None:
        print(f"\n{title}\n{HEADER}\n{'-' * len(HEADER)}")
        for name, per in res.items():
            mets = {lv: [metrics(run, truth, onset, rl) for run, rl in runs]
                    for lv, runs in per.items()}
            rows = table_rows(name, mets)
            if collapse and len({r[18:] for r in rows}) == 1:  # identical at every level
                rows = [f"{name:<11} {'all':>5}" + rows[0][17:]]
            print("\n".join(rows))

    def pct(x: float) -> str:
        return f"{100 * (x / omega_model - 1):+.4f} %"

    print(f"flexhil estimator benchmark: {seeds} seed(s) x gauge noise "
          f"{', '.join(f'{100 * lv:g}' for lv in levels)} % of rms; Ts = {TS_S * 1e3:g} ms; "
          f"motor onset {traces[0].t[onset]:.3f} s (command at {MOVE_START_S} s)")
    print("times [s] from onset over a 2.5 s window; errors in %: signed median / max |e| over "
          "seeds; 'none' = no estimate")
    print(f"omega truths: model {omega_model:.4f} rad/s; ring (rising zero crossings of the "
          f"true gauge, {ring_s:g} s trace) {omega_ring:.4f} ({pct(omega_ring)}), within onset+"
          f"[0.5, 2.5] s {omega_win:.4f} ({pct(omega_win)}); linearised unstuck servo+link "
          f"mode {omega_lin:.4f} ({pct(omega_lin)})")
    block(f"omega vs model truth {omega_model:.4f} rad/s (peers compared at the alg2 lock)",
          w_res, omega_model)
    print(f"\nomega vs ring truth {omega_ring:.4f} rad/s (medians)")
    print("\n".join(ring_rows(w_res, omega_ring, onset)))
    block(f"tau vs truth {TAU_TRUE_S} s (ZOH convention; xcorr lag minus 2*mu0 = "
          f"{2 * settings.mu0_s:g} s and Ts/2; peers compared at the OE lock)\n"
          "(the gauge does not enter: a method whose rows agree at every noise level and seed "
          "is shown once as 'all')", d_res, TAU_TRUE_S, collapse=True)
    print("\n".join(sanity_lines(cfg, settings, traces[0])))

    ticks = 700 if args.quick else 2500
    core, note = time_core(cfg, ticks)
    print()
    if core is not None:
        print_timing(f"compute: {note}.step (fits timed apart, via supervisor.run_fit) over a "
                     "closed-loop replay", core, "identifying", settings.fit_every_ticks)
    else:
        print(f"compute: {note}; timing the components instead")
        excl, incl, busy, fits = time_fallback(cfg, ticks)
        print_timing("components (SmithPredictor.step + estimator 2 + sentinel + exact-delay "
                     "update + sentinel + retune), closed-loop replay", (excl, incl, busy, fits),
                     "estimator-2 ticks", settings.fit_every_ticks)
    f = np.asarray(fit_cost) * 1e3
    print(f"  exact-delay fits of the benchmark traces (identify): median {np.median(f):.2f} ms, "
          f"max {np.max(f):.2f} ms over {len(f)} fits")


if __name__ == "__main__":
    main()
