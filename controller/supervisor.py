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
  identifying, ``error_holdoff_s`` after the last restart or retune. A trigger restarts estimator 2
  at once (free of initial conditions, §4; the mismatch is the excitation). A trigger while r is
  at rest means the loop excites itself, most likely a wrong τ* (a τ* error of 0.1 s destabilises
  it even at rest), which the output-error fit cannot re-identify before the next rest and
  maneuver (§3): Kd is then detuned by ``error_kd_factor`` ("safe" mode) until the next τ lock.
* **Retune**: at each lock the predictor gets the latest locked ŵ, k̂ (ω lock) and τ̂, μ̂ (τ lock),
  with (α, Kd) from the tuning rule at ŵ, bumplessly via ``SmithPredictor.retune``. With
  ``smith.adaptive = false`` the estimators still run (telemetry) but nothing is retuned.
* **Fits**: the exact delay fit is O(N) (2–3 ms here). It is due every ``estimator.fit_every_ticks``
  ticks (``wants_fit``); with ``inline_fit`` (default) :meth:`step` runs it, otherwise the caller
  runs :meth:`run_fit` between two steps (same thread). The τ sentinel is offered the latest fit
  result at every tick, as in :mod:`controller.identify`.

Units: angles [rad], torques [N·m], ω [rad/s], times [s]; ``tick`` counts calls of :meth:`step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from controller.estimator_delay import INVALID as DELAY_INVALID
from controller.estimator_delay import (
    DelayEstimate,
    DelayEstimator,
    ExactDelayEstimator,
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

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> RestartPolicy:
        """Read the [supervisor] section of the parsed hil.toml."""
        s = cfg["supervisor"]
        return cls(**{name: s[name] for name in cls.__dataclass_fields__})


@dataclass(frozen=True)
class SupervisorSettings:
    """Everything the supervisor reads from hil.toml."""

    identify: IdentifySettings
    policy: RestartPolicy
    tuning: TuningRule
    oe_max_rel_residual: float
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
            adaptive=bool(cfg["smith"]["adaptive"]),
        )


def build_delay_estimator(s: IdentifySettings, max_rel_residual: float) -> DelayEstimator:
    """The delay estimator of ``s.delay_method`` (exact: with the residual gate of hil.toml)."""
    noise = s.encoder_lsb_rad / math.sqrt(12.0)
    if s.delay_method == "exact":
        return ExactDelayEstimator(
            s.ts_s, s.tau_max_s, s.mu0_s, s.onset_threshold_rad, s.input_hold,
            max_rel_residual=max_rel_residual, noise_std_rad=noise,
        )
    return make_delay_estimator(
        s.delay_method, s.ts_s, s.onset_threshold_rad, tau_max=s.tau_max_s, mu0=s.mu0_s,
        cond_max=s.cond_max, input_hold=s.input_hold, noise_std_rad=noise,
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
        self.omega_locked = False
        self.tau_locked = False
        self.wants_fit = False
        self.onset_tick: int | None = None
        self._freq_on = self._freq_pending = self._delay_on = False
        self._start_tick = 0
        self._theta_start = 0.0
        self._d_est: DelayEstimate = DELAY_INVALID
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
        """Durations of the delay fits of the current identification [s]."""
        return self._delay.fit_durations_s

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
        self.tick += 1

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
                self._tau_excited = abs(theta_m - self._theta_start) > self._theta_gate
            if self._tau_excited and (self.tick - self._start_tick) % self._fit_every == 0:
                self.wants_fit = True  # no fit before the excursion gate: it would be unused
                if self.inline_fit:
                    self.run_fit()
            st = self._sent_tau.update(self._d_est.tau, self._d_est.valid)
            if st.converged:
                self._lock_tau(st.value, self._d_est.mu)
        if self._freq_on:
            est = self._freq.update(theta_m, gauge)
            if not self._freq_excited:
                self._freq_excited = abs(gauge - self._gauge_rest) > self._gauge_gate
            if self.onset_tick is not None:  # excitation gate: never lock at rest
                st = self._sent_w.update(est.omega, est.valid and self._freq_excited)
                if st.converged:
                    self._lock_omega(st.value, est.k)
        self._check_done()

    def run_fit(self) -> DelayEstimate:
        """Run the due delay fit (O(N)); its result is offered to the τ sentinel from the next
        tick on (this tick too when called inside :meth:`step`). Call between two steps."""
        self.wants_fit = False
        if not self._delay_on:
            return DELAY_INVALID
        self._d_est = self._delay.fit()
        return self._d_est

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
            self._sent_tau.reset()
            self.tau_locked = False
            self._d_est = DELAY_INVALID
            self._delay.fit_durations_s.clear()
            if isinstance(self._delay, ExactDelayEstimator):
                self._delay.reset(mu0=float(self.smith.params.mu_s))
            else:
                self._delay.reset()
            self._delay_on = True
            self._tau_excited = False
            self._delay.onset_threshold_rad = self.onset_threshold_rad
            self._delay.update(self._u_rest, self._theta_prev)  # sample of tick − 1: the rest
        self._armed_from = self.tick + self._holdoff

    def _restart_maneuver(self) -> None:
        """New operator maneuver after a rest: restart both estimators."""
        self._begin("maneuver", tau_too=True)

    def _restart_error(self) -> None:
        """The prediction error says the plant changed: restart estimator 2 now (the mismatch is
        the excitation). If r is at rest, the loop is exciting itself: τ* may be wrong and cannot
        be re-identified before the next maneuver (MATH.md §3), so Kd is detuned by
        ``error_kd_factor`` until the next τ lock."""
        at_rest = self._rest_ticks >= self._rest_min
        self._begin("error", tau_too=False)
        self._delay_on = False
        self.onset_tick = self.tick
        self._freq_on = self._freq_excited = True
        if at_rest:
            self.safe = True
            self._retune()

    # ---------------------------------------------------------------- locks and retune

    def _lock_tau(self, tau: float, mu: float) -> None:
        self.tau_locked = True
        self._delay_on = False
        self.wants_fit = False
        self._delay.reset()
        self.safe = False
        ev = {"kind": "tau", "tick": self.tick, "value": tau, "mu": mu,
              "onset_tick": self.onset_tick}
        ev["applied"] = self._retune(tau=tau, mu=mu)
        _append(self.lock_events, ev)

    def _lock_omega(self, omega: float, k: float) -> None:
        self.omega_locked = True
        self._freq_on = self._freq_pending = False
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
            kd *= self.settings.policy.error_kd_factor
        try:
            self.smith.retune(omega, tau, mu, kd, alpha, k=k)
        except ValueError:  # out of the predictor's range (e.g. τ̂ > max_delay_s): keep the model
            self.tuning_errors += 1
            return False
        self._err.set_omega(omega)
        self._armed_from = self.tick + self._holdoff
        return True
