"""Adaptive supervisor: online identification, restart policy and retuning (MATH.md §3–§7, §9.5).

Holds estimator 2 (ŵ, k̂; §4), the delay estimator (τ̂, μ̂; §3, ``estimator.delay_method``,
exact output-error fit by default) and their sentinels (§5), and retunes the Smith predictor
(§6 eq. 32 by hil.toml [tuning], §7) on each lock. Per tick it sees the operator reference r, the
encoder θm [rad], the gauge Γ̂ [N·m] and the motor set point θm* = u [rad] just sent.

* **Maneuver restart** (§9.5): when r starts moving (|r − r_rest| > ``reference_deadband_rad``)
  after a rest of at least ``rest_s``, identification restarts: chains, Gram, stored samples and
  sentinels are reset. The model in use is kept until the new locks.
* **Excitation gate** (§9.4): the delay estimator starts at the maneuver start from the pre-start
  rest: its first sample is the previous tick (θm, and θm* averaged over the rest with time constant
  ``rest_average_s``, so that the gauge noise passed to θm* by D^α does not set its zero). It is
  invalid until the motor has moved, i.e. during the dead time. Motion onset: |θm − rest mean| above
  max(estimator.onset_threshold_lsb LSB, ``onset_jitter_factor`` × rest jitter rms), since the
  gauge noise passed by D^α to θm* makes the motor jitter by several LSB at rest (the onset is found
  60–100 ms after the move's first set point reaches the drive). Estimator 2 starts at that onset
  (``estimator.frequency_start = "onset"``) or at the restart ("start"); its sentinel is fed only
  after onset. Sentinels are fed only valid estimates
  taken once the motion has been large enough to identify anything: |Γ̂ − rest mean| above
  ``min_gauge_excursion_nm`` (ω) and |θm − rest mean| above ``min_motor_excursion_rad`` (τ); smaller
  moves (stick-slip twitches, ≤ 20 mrad) locked ω 1–3 % and τ 2 % off. They latch and stop their
  estimator. If the locks are not reached ``lock_timeout_s`` after onset (or no onset comes within
  τ_max + ``lock_timeout_s``), the remaining estimators are stopped.
* **Prediction-error restart** (§7, §9.5): e = y_meas − G*e^(−τ*s)u of the predictor is notched at
  w* and high-passed to remove −χ/k̂ (:class:`ErrorDetector`); its mean square over
  ``error_window_s`` is compared with ``error_threshold_rad``². The detector is armed when not
  identifying, ``error_holdoff_s`` after the last restart, retune or open loop (sensors missing:
  :meth:`Supervisor.open_loop`). A trigger restarts estimator 2
  at once (free of initial conditions, §4; the mismatch is the excitation) and re-identifies τ, μ
  at once from stored samples (exact method): the last τ_max + ``estimator.oe_history_transient_s``
  of (θm*, θm) are kept every tick, the fit scores the samples from ``error_fit_skip_s`` after the
  trigger on with a free offset and initial motor response (the loop's own actions excite
  θm* → θm; a held set point or drive fault before does not matter), and its τ sentinel is fed
  once θm has moved ``error_min_motor_excursion_rad`` peak to peak there. A maneuver in safe mode
  keeps that fit running (or starts one from stored samples: the link may still vibrate).
* **Safe mode**: a trigger while r is at rest means the loop excites itself, most likely a wrong τ*
  (a delay jump; a τ* error of 0.1 s destabilises the loop at rest). With τ* wrong by ≥ 0.1 s every
  Kd > 0 makes the link mode grow (σ = +0.2 … +1 1/s for Kd × 0.1 … 1), Kd = 0 leaves it as it is:
  Kd is multiplied by ``error_kd_factor`` until the τ lock. At rest the motor moves ~10 mrad, so
  its stick-slip leaves a relative residual of ~0.2 (above ``estimator.oe_max_rel_residual``, no
  lock) and biases τ̂ by +1–2 %; fits up to ``error_fit_max_rel_residual`` that leave the model in
  use ``error_fit_reference_ratio`` times more residual, with τ̂ below τ_max minus
  ``estimator.oe_history_transient_s`` (not at the edge), feed a second sentinel, whose value
  becomes a **provisional** τ* with Kd × ``error_provisional_kd_factor`` (0.5 damps the link for
  τ* errors within ±5 %, σ ≤ −0.26 1/s). It is not a lock. Safe mode ends at the τ lock, or at
  the ω lock after it if ŵ has not locked since the trigger (a payload change also triggers it).
* **Retune**: at each lock the predictor gets the latest locked ŵ, k̂ (ω lock) and τ̂, μ̂ (τ lock),
  with (α, Kd) from the tuning rule at ŵ, bumplessly via ``SmithPredictor.retune``. With
  ``smith.adaptive = false`` the estimators still run (telemetry) but nothing is retuned.
* **Fits**: the exact delay fit is O(N) (2–10 ms here). It is due every
  ``estimator.fit_every_ticks`` ticks (``wants_fit``); with ``inline_fit`` (default) :meth:`step`
  runs it, otherwise the caller runs :meth:`run_fit` between two steps (same thread), or runs the
  closure of :meth:`take_fit_job` (a snapshot) in a worker thread and gives its result to
  :meth:`apply_fit_result` in the tick thread (:class:`controller.fitting.FitRunner`); results of
  an identification since restarted, stopped or locked are dropped. The τ sentinel is offered
  the latest fit result at every tick, as in :mod:`controller.identify`.

Units: angles [rad], torques [N·m], ω [rad/s], times [s]; ``tick`` counts calls of :meth:`step`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

from controller.estimator_delay import INVALID as DELAY_INVALID
from controller.estimator_delay import (
    DelayEstimate,
    DelayEstimator,
    ExactDelayEstimator,
    FitOutcome,
    make_delay_estimator,
)
from controller.estimator_frequency import FrequencyEstimator
from controller.identify import IdentifySettings
from controller.tuning import TuningRule


class Retunable(Protocol):
    """What the supervisor needs of the predictor (:class:`controller.smith.SmithPredictor`)."""

    params: Any
    prediction_error: float

    def retune(
        self, omega: float, tau: float, mu: float, kd: float, alpha: float, k: float | None = None
    ) -> None: ...


@dataclass(frozen=True)
class RestartPolicy:
    """hil.toml [supervisor]: rest and maneuver detection, timeouts, prediction-error detector."""

    rest_s: float
    reference_deadband_rad: float
    rest_average_s: float
    onset_jitter_factor: float
    min_gauge_excursion_nm: float
    min_motor_excursion_rad: float
    lock_timeout_s: float
    restart_on_error: bool
    error_notch_q: float
    error_highpass_s: float
    error_window_s: float
    error_threshold_rad: float
    error_holdoff_s: float
    error_kd_factor: float
    error_fit_skip_s: float
    error_min_motor_excursion_rad: float
    error_fit_max_rel_residual: float
    error_fit_reference_ratio: float
    error_provisional_kd_factor: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> RestartPolicy:
        """Read the [supervisor] section of the parsed hil.toml."""
        s = cfg["supervisor"]
        return cls(**{name: s[name] for name in cls.__dataclass_fields__})


def _tagged(gen: int, job: Callable[[], Any]) -> tuple[int, Any]:
    """Run a fit ``job`` and tag its outcome with the identification generation ``gen``."""
    return gen, job()


def _identity(value: Any) -> Any:
    return value


@dataclass(frozen=True)
class SupervisorSettings:
    """Everything the supervisor reads from hil.toml."""

    identify: IdentifySettings
    policy: RestartPolicy
    tuning: TuningRule
    oe_max_rel_residual: float
    oe_history_transient_s: float
    adaptive: bool

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float | None = None) -> SupervisorSettings:
        """[estimator], [sentinel.*], [supervisor], [tuning], smith.adaptive; Ts [s] defaults to
        the rig tick."""
        extra = {} if ts_s is None else {"ts_s": ts_s}
        return cls(
            identify=IdentifySettings.from_config(cfg, **extra),
            policy=RestartPolicy.from_config(cfg),
            tuning=TuningRule.from_config(cfg),
            oe_max_rel_residual=float(cfg["estimator"]["oe_max_rel_residual"]),
            oe_history_transient_s=float(cfg["estimator"]["oe_history_transient_s"]),
            adaptive=bool(cfg["smith"]["adaptive"]),
        )


def build_delay_estimator(s: IdentifySettings, max_rel_residual: float) -> DelayEstimator:
    """The delay estimator of ``s.delay_method`` (exact: with the residual gate of hil.toml)."""
    return make_delay_estimator(
        s.delay_method, s.ts_s, s.onset_threshold_rad, tau_max=s.tau_max_s, mu0=s.mu0_s,
        cond_max=s.cond_max, input_hold=s.input_hold,
        noise_std_rad=s.encoder_lsb_rad / math.sqrt(12.0), max_rel_residual=max_rel_residual,
    )


MAX_EVENTS = 1000  # lock and restart events kept (the oldest are dropped)


def _append(events: list[dict[str, Any]], event: dict[str, Any]) -> None:
    """Append, keeping the last MAX_EVENTS entries (a bus process runs for days)."""
    events.append(event)
    if len(events) > MAX_EVENTS:
        del events[0]


def _ewma_gain(time_constant_s: float, ts_s: float) -> float:
    """Gain a of x += a·(input − x) for a first-order low-pass of the given time constant."""
    return 1.0 - math.exp(-ts_s / time_constant_s)


class ErrorDetector:
    """Mean square of the prediction error e [rad²] after a notch at w*, then a high-pass.

    The notch (zeros at e^(±jw*Ts), poles at ρe^(±jw*Ts), ρ = exp(−w*Ts/(2Q)), unit DC gain) removes
    the predictor model's own undamped mode: the filtered predictor makes it unobservable in ŷ
    (F(jw*)e^(−jw*τ*) = 1, MATH.md §7), so once excited (a change of w* mid-motion) it stays in e
    forever without affecting the loop. The first-order high-pass then removes −χ/k̂.
    """

    __slots__ = ("_ts", "_q", "_b1", "_a1", "_a2", "_g", "_s1", "_s2", "_x", "_lp", "_ms",
                 "_a_hp", "_a_ms")

    def __init__(self, ts_s: float, omega_rad_s: float, notch_q: float, highpass_s: float,
                 window_s: float) -> None:
        """Ts [s]; notch frequency w* [rad/s] and quality Q; high-pass and mean-square time
        constants [s]."""
        self._ts = ts_s
        self._q = notch_q
        self._a_hp = _ewma_gain(highpass_s, ts_s)
        self._a_ms = _ewma_gain(window_s, ts_s)
        self._x = math.nan
        self._lp = math.nan
        self._ms = 0.0
        self._s1 = self._s2 = 0.0
        self.set_omega(omega_rad_s)

    @property
    def mean_square(self) -> float:
        """Current mean square of the filtered e [rad²]."""
        return self._ms

    def set_omega(self, omega_rad_s: float) -> None:
        """Move the notch to w* [rad/s] (its state is kept)."""
        c = math.cos(omega_rad_s * self._ts)
        rho = math.exp(-omega_rad_s * self._ts / (2.0 * self._q))
        self._b1 = -2.0 * c
        self._a1 = -2.0 * rho * c
        self._a2 = rho * rho
        self._g = (1.0 + self._a1 + self._a2) / (2.0 + self._b1)

    def _rest(self, x: float) -> None:
        """Notch state (DF-II transposed) at rest for the constant input x: output x."""
        self._s2 = self._g * x - self._a2 * x
        self._s1 = self._g * self._b1 * x - self._a1 * x + self._s2

    def update(self, e: float) -> float:
        """Feed one e [rad]; return the mean square [rad²]."""
        if self._x != self._x:
            self._x = self._lp = e
            self._rest(e)
            return self._ms
        self._x = e
        g = self._g
        y = g * e + self._s1
        self._s1 = g * self._b1 * e - self._a1 * y + self._s2
        self._s2 = g * e - self._a2 * y
        self._lp += self._a_hp * (y - self._lp)
        hp = y - self._lp
        self._ms += self._a_ms * (hp * hp - self._ms)
        return self._ms


class Supervisor:
    """Identification, restart policy and retuning; ``step(r, theta_m, gauge, u)`` per tick."""

    def __init__(self, settings: SupervisorSettings, smith: Retunable,
                 inline_fit: bool = True) -> None:
        """settings: see :class:`SupervisorSettings`; smith: the predictor to retune;
        inline_fit: run the due delay fit inside :meth:`step` (else call :meth:`run_fit`)."""
        self.settings = settings
        self.smith = smith
        self.inline_fit = inline_fit
        ident, pol = settings.identify, settings.policy
        ts = ident.ts_s
        self.ts_s = ts
        self._freq = FrequencyEstimator(ts, ident.cond_max)
        self._delay = build_delay_estimator(ident, settings.oe_max_rel_residual)
        self._sent_w = ident.omega_sentinel.build()
        self._sent_tau = ident.tau_sentinel.build()
        self._sent_prov = ident.tau_sentinel.build()  # provisional τ from stored samples
        self._onset_rad = ident.onset_threshold_rad
        self._fit_every = ident.fit_every_ticks
        self._freq_at_start = ident.frequency_start == "start"
        self._rest_min = max(1, round(pol.rest_s / ts))
        self._deadband = pol.reference_deadband_rad
        self._a_rest = _ewma_gain(pol.rest_average_s, ts)
        self._timeout = max(1, round(pol.lock_timeout_s / ts))
        self._no_onset_timeout = self._timeout + round(ident.tau_max_s / ts)
        self._err = ErrorDetector(ts, float(smith.params.omega_rad_s), pol.error_notch_q,
                                  pol.error_highpass_s, pol.error_window_s)
        self._thr2 = pol.error_threshold_rad**2
        self._holdoff = round(pol.error_holdoff_s / ts)
        self._gauge_gate = pol.min_gauge_excursion_nm
        self._theta_gate = pol.min_motor_excursion_rad
        self._jitter_factor = pol.onset_jitter_factor
        self._error_restarts = pol.restart_on_error and settings.adaptive
        # samples (θm*, θm) kept for a re-identification from stored samples after an error
        # trigger (MATH.md §9.5): τ_max plus the transient of M before the first scored one
        self._window_fits = isinstance(self._delay, ExactDelayEstimator)
        self._hist_n = math.ceil((ident.tau_max_s + settings.oe_history_transient_s) / ts)
        self._skip = round(pol.error_fit_skip_s / ts)
        self._window_gate = pol.error_min_motor_excursion_rad
        self._strict_rel = settings.oe_max_rel_residual
        self._ref_ratio = pol.error_fit_reference_ratio
        # a provisional τ̂ within the last history transient of τ_max is at the edge of the range
        self._prov_tau_max = ident.tau_max_s - settings.oe_history_transient_s
        self._init_state()

    def _init_state(self) -> None:
        """Counters, event lists and the per-restart state at construction."""
        self.lock_events: list[dict[str, Any]] = []
        self.restart_events: list[dict[str, Any]] = []
        self.tick = 0
        self.restarts = 0
        self.timeouts = 0
        self.tuning_errors = 0
        self.identifying = False
        self.safe = False
        self.provisional = False
        self.provisional_events: list[dict[str, Any]] = []
        self._omega_trusted = True  # ŵ locked since the last error trigger (or none yet)
        self.omega_locked = False
        self.tau_locked = False
        self.wants_fit = False
        self.onset_tick: int | None = None
        self._freq_on = self._freq_pending = self._delay_on = False
        self._start_tick = 0
        self._theta_start = 0.0
        self._d_est: DelayEstimate = DELAY_INVALID
        self._d_rel = math.nan  # relative residual of _d_est
        self._d_ref_rel = math.nan  # that of the model in use on the same samples
        self._r_anchor = math.nan
        self._rest_ticks = self._rest_min  # at rest since −∞ before the first tick
        self._u_rest = math.nan
        self._theta_prev = math.nan
        self._theta_rest = math.nan
        self._theta_var = 0.0
        self._gauge_rest = math.nan
        self._freq_excited = self._tau_excited = False
        self.onset_threshold_rad = self._onset_rad
        self._armed_from = self._holdoff
        self._hist_u = [0.0] * self._hist_n
        self._hist_theta = [0.0] * self._hist_n
        self._hist_i = self._hist_fill = 0
        self._window = False  # the τ identification runs on stored samples (error trigger)
        self._win_from = 0  # its first scored tick
        self._win_gate = self._window_gate  # its θm peak-to-peak excursion gate [rad]
        self._win_lo, self._win_hi = math.inf, -math.inf  # θm range since then
        self._fit_gen = 0  # identification generation: fit results of older ones are stale
        self._durations: list[float] = []

    @classmethod
    def from_config(cls, cfg: dict[str, Any], smith: Retunable, ts_s: float | None = None,
                    inline_fit: bool = True) -> Supervisor:
        """Build from the parsed hil.toml for the given predictor."""
        return cls(SupervisorSettings.from_config(cfg, ts_s), smith, inline_fit)

    # ---------------------------------------------------------------- telemetry helpers

    @property
    def omega_ratio(self) -> float:
        """S/|Z| of the ω sentinel since the last restart (nan when not fed)."""
        return self._sent_w.state.ratio

    @property
    def tau_ratio(self) -> float:
        """S/|Z| of the τ sentinel since the last restart (nan when not fed)."""
        return self._sent_tau.state.ratio

    @property
    def pe_rms(self) -> float:
        """RMS of the high-passed prediction error over ``error_window_s`` [rad]."""
        return math.sqrt(self._err.mean_square)

    @property
    def error_armed(self) -> bool:
        """The prediction-error detector may trigger a restart at this tick."""
        return (self._error_restarts and self.tick >= self._armed_from
                and not (self.identifying or self.safe))

    @property
    def fit_durations_s(self) -> list[float]:
        """Durations of the delay fits of the current (or last) identification [s]."""
        return self._durations

    @property
    def window_fit(self) -> bool:
        """The τ identification in progress runs on stored samples (error trigger, §9.5)."""
        return self._delay_on and self._window

    # ---------------------------------------------------------------- per tick

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float, u_rad: float) -> None:
        """One tick: reference r, encoder θm, gauge Γ̂ of this tick and the set point u sent."""
        if abs(r_rad - self._r_anchor) > self._deadband:
            if self._rest_ticks >= self._rest_min and self.tick > 0:
                self._restart_maneuver()
            self._r_anchor = r_rad
            self._rest_ticks = 0
        elif self._r_anchor != self._r_anchor:  # first tick: nan anchor
            self._r_anchor = r_rad
        else:
            self._rest_ticks += 1
        self._track_rest(u_rad, theta_m_rad, gauge_nm)
        self._watch_error()
        if self.identifying:
            self._identify(theta_m_rad, gauge_nm, u_rad)
        self._theta_prev = theta_m_rad
        i = self._hist_i
        self._hist_u[i] = u_rad
        self._hist_theta[i] = theta_m_rad
        self._hist_i = i + 1 if i + 1 < self._hist_n else 0
        if self._hist_fill < self._hist_n:
            self._hist_fill += 1
        self.tick += 1

    def open_loop(self) -> None:
        """The loop is open this tick (its sensors are missing, e.g. a link cut): the prediction
        error when they return says nothing of the plant, so the error detector is disarmed until
        ``error_holdoff_s`` after it. (Not while the drive's watchdog holds the arm: a delay jump
        leaves a gap in the set points longer than the watchdog, and the error after it is how
        the new delay is found at rest.)"""
        self._armed_from = max(self._armed_from, self.tick + self._holdoff)

    def take_over_reference(self, r_rad: float) -> None:
        """The operator's reference replaces a stand-in (a controller holding the arm where it
        found it until the first reference came). A jump to ``r_rad`` smaller than
        ``min_motor_excursion_rad`` is not an operator maneuver (a few encoder LSB would start
        identifying on jitter, and its lock timeout would end the identification of the real
        move after it); a larger one (a console whose first reference is a move) is."""
        if abs(r_rad - self._r_anchor) < self._theta_gate:
            self._r_anchor = r_rad

    def _track_rest(self, u: float, theta_m: float, gauge: float) -> None:
        """EWMA of θm*, Γ̂ and θm with its jitter variance (frozen while identifying)."""
        if self._u_rest != self._u_rest:
            self._u_rest = u
            self._theta_rest = theta_m
            self._gauge_rest = gauge
            return
        if self.identifying:
            return
        a = self._a_rest
        self._u_rest += a * (u - self._u_rest)
        dev = theta_m - self._theta_rest
        self._theta_rest += a * dev
        self._theta_var += a * (dev * dev - self._theta_var)
        self._gauge_rest += a * (gauge - self._gauge_rest)

    def _watch_error(self) -> None:
        """Filter e, track its mean square, restart estimator 2 when it is too large."""
        e = self.smith.prediction_error
        if e != e:  # nan before the predictor's first step
            return
        if self._err.update(e) > self._thr2 and self.error_armed:
            self._restart_error()

    def _identify(self, theta_m: float, gauge: float, u: float) -> None:
        """Run the active estimators and sentinels for this tick; handle locks and timeouts."""
        if (self.onset_tick is None
                and abs(theta_m - self._theta_start) > self.onset_threshold_rad):
            self.onset_tick = self.tick
            self._freq_on = self._freq_pending
        if self._delay_on:
            self._delay.update(u, theta_m)
            if not self._tau_excited:
                self._tau_excited = self._motor_excited(theta_m)
            if self._tau_excited and (self.tick - self._start_tick) % self._fit_every == 0:
                self.wants_fit = True  # no fit before the excursion gate: it would be unused
                if self.inline_fit:
                    self.run_fit()
            d = self._d_est
            st = self._sent_tau.update(d.tau, d.valid and not self._d_rel > self._strict_rel)
            if st.converged:
                self._lock_tau(st.value, d.mu)
            elif self._window and self.safe and not self.provisional:
                rejects = self._d_ref_rel >= self._ref_ratio * self._d_rel  # the model in use
                inside = d.tau < self._prov_tau_max  # not at the edge of the searched range
                sp = self._sent_prov.update(d.tau, d.valid and rejects and inside)
                if sp.converged:
                    self._set_provisional(sp.value, d.mu)
        if self._freq_on:
            est = self._freq.update(theta_m, gauge)
            if not self._freq_excited:
                self._freq_excited = abs(gauge - self._gauge_rest) > self._gauge_gate
            if self.onset_tick is not None:  # excitation gate: never lock at rest
                st = self._sent_w.update(est.omega, est.valid and self._freq_excited)
                if st.converged:
                    self._lock_omega(st.value, est.k)
        self._check_done()

    def _motor_excited(self, theta_m: float) -> bool:
        """τ excursion gate: |θm − rest mean| > ``min_motor_excursion_rad`` after a maneuver
        start; for a fit from stored samples, θm peak to peak over the scored samples above
        ``error_min_motor_excursion_rad`` (error trigger) or ``min_motor_excursion_rad``."""
        if not self._window:
            return abs(theta_m - self._theta_start) > self._theta_gate
        if self.tick < self._win_from:
            return False
        self._win_lo = min(self._win_lo, theta_m)
        self._win_hi = max(self._win_hi, theta_m)
        return self._win_hi - self._win_lo > self._win_gate

    def run_fit(self) -> DelayEstimate:
        """Run the due delay fit (O(N)) in this thread; its result is offered to the τ sentinel
        from the next tick on (this tick too when called inside :meth:`step`). Call between two
        steps."""
        self.wants_fit = False
        if not self._delay_on:
            return DELAY_INVALID
        self.apply_fit_result(self._fit_job()())
        return self._d_est

    def take_fit_job(self) -> Callable[[], Any] | None:
        """The due fit as a closure over a snapshot (copies) of the samples and the warm start,
        to run in any thread, its result to be given to :meth:`apply_fit_result` (tick thread);
        None when no fit is due. Clears ``wants_fit``."""
        if not self.wants_fit:
            return None
        self.wants_fit = False
        return self._fit_job() if self._delay_on else None

    def _fit_job(self) -> Callable[[], tuple[int, Any]]:
        """Fit job tagged with the identification generation (the Padé fit is O(1): run now).
        The job pickles, so it may run in another process."""
        gen = self._fit_gen
        if isinstance(self._delay, ExactDelayEstimator):
            return partial(_tagged, gen, self._delay.fit_job())
        return partial(_tagged, gen, partial(_identity, self._delay.fit()))

    def apply_fit_result(self, result: Any) -> None:
        """Install a result of a :meth:`take_fit_job` closure (tick thread, between two steps) as
        the inline fit would: offered to the τ sentinel from the next tick on. Results of an
        identification that has since been restarted, stopped or locked are dropped."""
        gen, outcome = result
        if gen != self._fit_gen or not self._delay_on:
            return
        if isinstance(outcome, FitOutcome):
            self._d_est = self._delay.apply(outcome)
            self._d_rel = outcome.rel_residual
            self._d_ref_rel = outcome.reference_rel
            if outcome.duration_s > 0.0:
                self._durations.append(outcome.duration_s)
        else:
            self._d_est = outcome
            self._d_rel = self._d_ref_rel = math.nan
            self._durations.extend(self._delay.fit_durations_s[-1:])

    def _check_done(self) -> None:
        """End identification when both estimators stopped, or on timeout."""
        if not (self._freq_pending or self._delay_on):
            self.identifying = False
            return
        if self.onset_tick is not None:
            late = self.tick - self.onset_tick >= self._timeout
        else:
            late = self.tick - self._start_tick >= self._no_onset_timeout
        if late:
            self.timeouts += 1
            self._stop_all()

    def _stop_all(self) -> None:
        """Stop every estimator (timeout), keeping the model in use."""
        self._freq_on = self._freq_pending = self._delay_on = False
        self.wants_fit = False
        self.identifying = False
        self._fit_gen += 1
        self._delay.reset()  # free the stored samples

    # ---------------------------------------------------------------- restarts

    def _begin(self, reason: str, tau_too: bool) -> None:
        """Common restart: reset estimator 2 and its sentinel (and the τ side if tau_too)."""
        self.restarts += 1
        _append(self.restart_events, {"reason": reason, "tick": self.tick})
        self.identifying = True
        self._start_tick = self.tick
        self.onset_tick = None
        self._theta_start = self._theta_rest
        self.onset_threshold_rad = max(
            self._onset_rad, self._jitter_factor * math.sqrt(self._theta_var))
        self._freq_excited = False
        self._freq.reset()
        self._sent_w.reset()
        self.omega_locked = False
        self._freq_pending = True
        self._freq_on = self._freq_at_start
        if tau_too:
            self._reset_tau()
            self._delay.update(self._u_rest, self._theta_prev)  # sample of tick − 1: the rest
        self._armed_from = self.tick + self._holdoff

    def _reset_tau(self) -> None:
        """Reset the delay estimator (μ0 = μ* in use) and the τ sentinel; start the τ side."""
        self._sent_tau.reset()
        self._sent_prov.reset()
        self.tau_locked = False
        self._d_est = DELAY_INVALID
        self._d_rel = self._d_ref_rel = math.nan
        self._durations = []
        self._fit_gen += 1
        self.wants_fit = False
        if isinstance(self._delay, ExactDelayEstimator):
            self._delay.reset(mu0=float(self.smith.params.mu_s))
        else:
            self._delay.reset()
        self._delay.onset_threshold_rad = self.onset_threshold_rad
        self._delay_on = True
        self._tau_excited = False
        self._window = False

    def _history(self) -> tuple[list[float], list[float]]:
        """The stored (θm*, θm) of the last ticks, oldest first (up to tick − 1)."""
        n, i = self._hist_fill, self._hist_i
        if n < self._hist_n:
            return self._hist_u[:n], self._hist_theta[:n]
        return self._hist_u[i:] + self._hist_u[:i], self._hist_theta[i:] + self._hist_theta[:i]

    def _restart_maneuver(self) -> None:
        """New operator maneuver after a rest: restart both estimators. In safe mode the link
        may still vibrate (the motor is not at rest): a delay fit from stored samples still
        running since the error trigger goes on (the maneuver adds excitation), else one starts,
        scored from the maneuver start."""
        keep = self.safe and self._delay_on and self._window
        self._begin("maneuver", tau_too=not keep)
        if not keep and self.safe and self._window_fits and self._hist_fill:
            self._start_from_history(0, self._theta_gate)

    def _start_from_history(self, skip: int, gate: float) -> None:
        """(Re)start the delay fit from the stored samples (§9.5), scored from ``skip`` ticks
        after this one, its τ sentinel fed once θm has moved ``gate`` [rad] peak to peak there."""
        self._reset_tau()
        ref, meas = self._history()
        assert isinstance(self._delay, ExactDelayEstimator)
        p = self.smith.params
        self._delay.start_from_history(ref, meas, len(ref) + skip,
                                       self.settings.policy.error_fit_max_rel_residual,
                                       (float(p.tau_s), float(p.mu_s)))
        self._delay.onset_threshold_rad = self._onset_rad  # the rest jitter may have the kick
        self._window = True
        self._win_from = self.tick + skip
        self._win_gate = gate
        self._win_lo, self._win_hi = math.inf, -math.inf

    def _restart_error(self) -> None:
        """The prediction error says the plant changed (MATH.md §9.5): restart estimator 2 now
        (the mismatch is the excitation) and re-identify τ, μ from stored samples (the loop's own
        actions excite θm* → θm; scored from ``error_fit_skip_s`` after the trigger, with the
        input history before). If r is at rest, the loop is exciting itself, most likely a wrong
        τ*: Kd is then detuned by ``error_kd_factor`` (with τ* wrong by ≥ 0.1 s any Kd > 0 makes
        the link mode grow, Kd = 0 leaves it as it is) until a provisional τ*
        (:meth:`_set_provisional`) or the τ lock."""
        at_rest = self._rest_ticks >= self._rest_min
        self._omega_trusted = False
        self._begin("error", tau_too=False)
        self.onset_tick = self.tick
        self._freq_on = self._freq_excited = True
        if self._window_fits and self._hist_fill:
            self._start_from_history(self._skip, self._window_gate)
        else:
            self._delay_on = False
        if at_rest:
            self.safe = True
            self._retune()

    # ---------------------------------------------------------------- locks and retune

    def _set_provisional(self, tau: float, mu: float) -> None:
        """Safe mode after an error trigger at rest: the stored-sample fits agree on a τ̂ that
        explains θm (relative residual ≤ ``error_fit_max_rel_residual``) but not well enough for
        a lock (the motor's stick-slip at the ~10 mrad of motion at rest biases τ̂ by +1–2 %).
        The predictor gets it with Kd × ``error_provisional_kd_factor`` (0.5 damps the link for
        τ* errors within ±5 %), so the link is damped until the τ lock; not a lock."""
        self.provisional = True  # before the retune: it sets the Kd factor
        ev = {"tick": self.tick, "tau": tau, "mu": mu, "onset_tick": self.onset_tick}
        ev["applied"] = self.provisional = self._retune(tau=tau, mu=mu)
        _append(self.provisional_events, ev)

    def _lock_tau(self, tau: float, mu: float) -> None:
        self.tau_locked = True
        self._delay_on = False
        self.wants_fit = False
        self._fit_gen += 1
        self._delay.reset()
        # safe mode ends once the model is trusted again: ŵ too, if not locked since the trigger
        self.safe = self.safe and not self._omega_trusted
        self.provisional = self.provisional and self.safe
        ev = {"kind": "tau", "tick": self.tick, "value": tau, "mu": mu,
              "onset_tick": self.onset_tick}
        ev["applied"] = self._retune(tau=tau, mu=mu)
        _append(self.lock_events, ev)

    def _lock_omega(self, omega: float, k: float) -> None:
        self.omega_locked = True
        self._omega_trusted = True
        self._freq_on = self._freq_pending = False
        if self.tau_locked:  # τ locked since the restart, safe mode waited for ŵ
            self.safe = self.provisional = False
        ev = {"kind": "omega", "tick": self.tick, "value": omega, "k": k,
              "onset_tick": self.onset_tick}
        ev["applied"] = self._retune(omega=omega, k=k)
        _append(self.lock_events, ev)

    def _retune(self, **new: float) -> bool:
        """Retune the predictor with the new values (others as in use), (α, Kd) by the tuning
        rule at ŵ (Kd detuned in safe mode); False when not applied."""
        if not self.settings.adaptive:
            return False
        p = self.smith.params
        omega = new.get("omega", p.omega_rad_s)
        tau = new.get("tau", p.tau_s)
        mu = new.get("mu", p.mu_s)
        k = new.get("k", p.k_nm_per_rad)
        try:
            alpha, kd, _ = self.settings.tuning.gains(omega)
        except ValueError:  # paper rule with ŵ ≥ ωc: keep the gains in use
            self.tuning_errors += 1
            alpha, kd = p.alpha, p.kd
        if self.safe:
            pol = self.settings.policy
            kd *= pol.error_provisional_kd_factor if self.provisional else pol.error_kd_factor
        try:
            self.smith.retune(omega, tau, mu, kd, alpha, k=k)
        except ValueError:  # out of the predictor's range (e.g. τ̂ > max_delay_s): keep the model
            self.tuning_errors += 1
            return False
        self._err.set_omega(omega)
        self._armed_from = self.tick + self._holdoff
        return True
