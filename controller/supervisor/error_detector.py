"""Prediction-error detector of the adaptive supervisor (MATH.md §7, §9.5 pitfall 5).

e = y_meas − G*e^(−τ*s)u of the predictor [rad] is notched at w*, low-passed to remove the gauge
noise and high-passed to remove −χ/k̂ (:class:`ErrorFilter`); its mean square over
``error_window_s`` [rad²] against ``error_threshold_rad``² says the plant has changed
(:class:`ErrorDetector`). Times [s], frequencies [rad/s], ticks of Ts.
"""

from __future__ import annotations

import math

from controller.supervisor.settings import RestartPolicy


def ewma_gain(time_constant_s: float, ts_s: float) -> float:
    """Gain a of x += a·(input − x) for a first-order low-pass of the given time constant."""
    return 1.0 - math.exp(-ts_s / time_constant_s)


class ErrorFilter:
    """Mean square of the prediction error e [rad²] after a notch at w*, a low-pass, then a
    high-pass.

    The notch (zeros at e^(±jw*Ts), poles at ρe^(±jw*Ts), ρ = exp(−w*Ts/(2Q)), unit DC gain) removes
    the predictor model's own undamped mode: the filtered predictor makes it unobservable in ŷ
    (F(jw*)e^(−jw*τ*) = 1, MATH.md §7), so once excited (a change of w* mid-motion) it stays in e
    forever without affecting the loop. A first-order low-pass then removes most of the gauge
    noise: white, σ/k̂ rms in e (9 mrad at σ = 0.015 N·m, above the restart threshold), while a
    changed plant shows at the link's frequencies; it passes a fraction √(a/(2 − a)) of the
    noise's rms, a = 1 − exp(−ω_lp·Ts) (0.22 at 50 rad/s). The first-order high-pass then
    removes −χ/k̂.
    """

    __slots__ = ("_ts", "_q", "_b1", "_a1", "_a2", "_g", "_s1", "_s2", "_x", "_ln", "_lp",
                 "_ms", "_a_ln", "_a_hp", "_a_ms")

    def __init__(self, ts_s: float, omega_rad_s: float, notch_q: float, highpass_s: float,
                 window_s: float, lowpass_rad_s: float = 0.0) -> None:
        """Ts [s]; notch frequency w* [rad/s] and quality Q; high-pass and mean-square time
        constants [s]; low-pass corner [rad/s] (0 = none)."""
        self._ts = ts_s
        self._q = notch_q
        self._a_ln = ewma_gain(1.0 / lowpass_rad_s, ts_s) if lowpass_rad_s > 0.0 else 1.0
        self._a_hp = ewma_gain(highpass_s, ts_s)
        self._a_ms = ewma_gain(window_s, ts_s)
        self._x = math.nan
        self._ln = math.nan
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
            self._x = self._ln = self._lp = e
            self._rest(e)
            return self._ms
        self._x = e
        g = self._g
        y = g * e + self._s1
        self._s1 = g * self._b1 * e - self._a1 * y + self._s2
        self._s2 = g * e - self._a2 * y
        self._ln += self._a_ln * (y - self._ln)
        self._lp += self._a_hp * (self._ln - self._lp)
        hp = self._ln - self._lp
        self._ms += self._a_ms * (hp * hp - self._ms)
        return self._ms


class ErrorDetector:
    """Calls for a restart when the filtered prediction error's mean square exceeds the threshold
    while armed. It is armed when enabled (smith.adaptive and supervisor.restart_on_error), when
    the supervisor is idle (neither identifying nor in safe mode: the model is being replaced
    anyway) and from ``holdoff`` ticks after the last restart, retune or open loop on: each of
    those leaves a transient in e that says nothing of the plant."""

    __slots__ = ("enabled", "_filter", "_threshold2", "_holdoff", "_armed_from")

    def __init__(self, error_filter: ErrorFilter, threshold_rad: float, holdoff_ticks: int,
                 enabled: bool = True) -> None:
        """error_filter: the filter of e; threshold on its rms [rad]; hold-off [ticks]."""
        self.enabled = enabled
        self._filter = error_filter
        self._threshold2 = threshold_rad**2
        self._holdoff = holdoff_ticks
        self._armed_from = holdoff_ticks

    @classmethod
    def from_policy(cls, ts_s: float, omega_rad_s: float, policy: RestartPolicy,
                    enabled: bool) -> ErrorDetector:
        """The detector of hil.toml [supervisor] at Ts [s], notched at w* [rad/s]."""
        error_filter = ErrorFilter(ts_s, omega_rad_s, policy.error_notch_q,
                                   policy.error_highpass_s, policy.error_window_s,
                                   policy.error_lowpass_rad_s)
        return cls(error_filter, policy.error_threshold_rad,
                   round(policy.error_holdoff_s / ts_s), enabled)

    @property
    def rms(self) -> float:
        """RMS of the filtered prediction error [rad]."""
        return math.sqrt(self._filter.mean_square)

    def armed(self, tick: int, idle: bool) -> bool:
        """May trigger at ``tick``; ``idle``: the supervisor is not identifying nor in safe mode."""
        return self.enabled and tick >= self._armed_from and idle

    def update(self, e: float) -> bool:
        """Feed this tick's e [rad] (nan before the predictor's first step: ignored); True when
        its filtered mean square is above the threshold (a restart if :meth:`armed`)."""
        if e != e:
            return False
        return self._filter.update(e) > self._threshold2

    def hold_off(self, tick: int) -> None:
        """A restart or retune at ``tick``: disarmed for the hold-off from it."""
        self._armed_from = tick + self._holdoff

    def open_loop(self, tick: int) -> None:
        """The loop is open at ``tick`` (its sensors are missing, e.g. a link cut): the error
        when they return says nothing of the plant, so the detector is disarmed until the
        hold-off after it (or a later end already set). Not while the drive's watchdog
        holds the arm: a delay jump leaves a gap in the set points longer than the watchdog,
        and the error after it is how the new delay is found at rest."""
        self._armed_from = max(self._armed_from, tick + self._holdoff)

    def set_omega(self, omega_rad_s: float) -> None:
        """A retune to w* [rad/s]: move the filter's notch there."""
        self._filter.set_omega(omega_rad_s)
