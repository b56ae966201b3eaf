"""The τ identification channel of the supervisor (MATH.md §3, §5, §9.5): the delay estimator
(τ̂, μ̂ [s] from θm* and θm [rad]), its τ sentinel, the provisional sentinel of safe mode, the
excursion gates and the delay fits, inline or as jobs for another thread or process.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, cast

from controller.estimator_delay import INVALID as DELAY_INVALID
from controller.estimator_delay import DelayEstimate, DelayEstimator, make_delay_estimator
from controller.identify import IdentifySettings
from controller.supervisor.modes import TauState
from controller.supervisor.settings import SupervisorSettings

# the states compared every tick, as module globals: an Enum member read through its class
# costs several times a global's (EnumType.__getattr__ makes class attribute reads slow)
_IDLE, _FROM_REST = TauState.IDLE, TauState.FROM_REST


def build_delay_estimator(s: IdentifySettings, max_rel_residual: float) -> DelayEstimator:
    """The delay estimator of ``s.delay_method`` (exact: with the residual gate of hil.toml)."""
    return make_delay_estimator(
        s.delay_method, s.ts_s, s.onset_threshold_rad, tau_max=s.tau_max_s, mu0=s.mu0_s,
        cond_max=s.cond_max, input_hold=s.input_hold,
        noise_std_rad=s.encoder_lsb_rad / math.sqrt(12.0), max_rel_residual=max_rel_residual,
    )


def _tagged(gen: int, job: Callable[[], Any]) -> tuple[int, Any]:
    """Run a fit ``job`` and tag its outcome with the identification generation ``gen``."""
    return gen, job()


class TauChannel:
    """Delay estimator, τ sentinel and provisional sentinel between two restarts.

    From rest (a maneuver), the estimator's first sample is the rest before the start and the
    excursion gate is |θm − rest mean| > ``min_motor_excursion_rad`` (smaller moves, stick-slip
    twitches, locked τ 2 % off); from stored samples, the gate is θm peak to peak over the scored
    samples. No fit is due before the gate (it would be unused).
    The τ sentinel is offered the latest fit at every tick, if its relative residual is within
    ``estimator.oe_max_rel_residual``; its lock latches and stops the estimator. Fit results of an
    identification since restarted, stopped or locked are dropped (a generation count).
    """

    def __init__(self, settings: SupervisorSettings) -> None:
        """Estimator, sentinels and gates of hil.toml (see :class:`SupervisorSettings`)."""
        ident, pol = settings.identify, settings.policy
        self.estimator = build_delay_estimator(ident, settings.oe_max_rel_residual)
        self._sentinel = ident.tau_sentinel.build()
        self._provisional = ident.tau_sentinel.build()
        self._fit_every = ident.fit_every_ticks
        self._onset_rad = ident.onset_threshold_rad
        self._min_excursion = pol.min_motor_excursion_rad
        self._error_skip = round(pol.error_fit_skip_s / ident.ts_s)
        self._error_gate = pol.error_min_motor_excursion_rad
        self._lock_rel = settings.oe_max_rel_residual
        self._history_rel = pol.error_fit_max_rel_residual
        self._ref_ratio = pol.error_fit_reference_ratio
        self._min_contrast = pol.error_fit_min_contrast
        # a provisional τ̂ within the last history transient of τ_max is at the edge of the range
        self._prov_tau_max = ident.tau_max_s - settings.oe_history_transient_s
        self.state = TauState.IDLE
        self.locked = False  # τ locked since the last restart of this channel
        self.wants_fit = False
        self.fit_durations_s: list[float] = []
        self._gen = 0  # identification generation: fit results of older ones are stale
        self._estimate: DelayEstimate = DELAY_INVALID
        self._rel = math.nan  # relative residual of _estimate
        self._ref_rel = math.nan  # that of the model in use on the same samples
        self._excited = False
        self._theta_start = 0.0  # rest mean of θm at a start from rest [rad]
        self._win_from = 0  # first scored tick of a start from stored samples
        self._win_gate = self._error_gate  # its θm peak-to-peak excursion gate [rad]
        self._win_lo, self._win_hi = math.inf, -math.inf  # θm range since then

    @property
    def running(self) -> bool:
        """The estimator is fed this tick."""
        return self.state is not _IDLE

    @property
    def starts_from_history(self) -> bool:
        """The estimator can start from stored samples."""
        return self.estimator.starts_from_history

    @property
    def ratio(self) -> float:
        """S/|Z| of the τ sentinel since the last restart (nan when not fed)."""
        return self._sentinel.state.ratio

    # ---------------------------------------------------------------- starts and stops

    def _reset(self, mu0_s: float) -> None:
        """Reset the estimator (grid μ0 [s]), the sentinels and the fit results."""
        self._sentinel.reset()
        self._provisional.reset()
        self.locked = False
        self._estimate = DELAY_INVALID
        self._rel = self._ref_rel = math.nan
        self.fit_durations_s = []
        self._gen += 1
        self.wants_fit = False
        self.estimator.reset(mu0=mu0_s)
        self._excited = False

    def restart_from_rest(self, mu0_s: float, onset_threshold_rad: float, theta_start_rad: float,
                          rest_sample: tuple[float, float]) -> None:
        """Start at a maneuver: μ0 = μ* in use [s], the onset gate and rest mean of θm [rad]; the
        first sample is the rest before it (θm* averaged over the rest, θm of the last tick)."""
        self._reset(mu0_s)
        self.estimator.onset_threshold_rad = onset_threshold_rad
        self._theta_start = theta_start_rad
        self.state = TauState.FROM_REST
        self.estimator.update(*rest_sample)

    def restart_from_history(self, ref: Sequence[float], meas: Sequence[float], tick: int,
                             model: tuple[float, float], after_error: bool) -> None:
        """Start from the stored samples (θm*, θm) up to tick − 1 (MATH.md §9.5) with the looser
        residual gate ``error_fit_max_rel_residual``; ``model`` = (τ*, μ*) [s] in use, whose
        relative residual the fits report too. After an error trigger the fit scores the samples
        from ``error_fit_skip_s`` after ``tick`` on and its τ sentinel is fed once θm has moved
        ``error_min_motor_excursion_rad`` peak to peak there; at a maneuver in safe mode, from
        ``tick`` on and ``min_motor_excursion_rad``. A fit whose delay is ambiguous (contrast
        below ``error_fit_min_contrast``) is offered as invalid to both sentinels."""
        skip = self._error_skip if after_error else 0
        self._reset(model[1])
        self.estimator.start_from_history(ref, meas, len(ref) + skip, self._history_rel, model,
                                          self._min_contrast)
        self.estimator.onset_threshold_rad = self._onset_rad  # the rest jitter may have the kick
        self.state = TauState.FROM_HISTORY
        self._win_from = tick + skip
        self._win_gate = self._error_gate if after_error else self._min_excursion
        self._win_lo, self._win_hi = math.inf, -math.inf

    def stop(self) -> None:
        """Stop the estimator (timeout or lock) and free its samples."""
        self.state = TauState.IDLE
        self.wants_fit = False
        self._gen += 1
        self.estimator.reset()

    # ---------------------------------------------------------------- per tick

    def update(self, u_rad: float, theta_m_rad: float, tick: int, since_start: int,
               inline_fit: bool) -> None:
        """Store this tick's (θm* = u, θm); a fit is due every ``fit_every_ticks`` ticks
        ``since_start`` the last restart once the excursion gate has passed: ``wants_fit``, or
        run now with ``inline_fit``."""
        self.estimator.update(u_rad, theta_m_rad)
        if not self._excited:
            self._excited = self._motor_excited(theta_m_rad, tick)
        if self._excited and since_start % self._fit_every == 0:
            self.wants_fit = True
            if inline_fit:
                self.run_fit()

    def _motor_excited(self, theta_m_rad: float, tick: int) -> bool:
        """The excursion gate of the class docstring."""
        if self.state is _FROM_REST:
            return abs(theta_m_rad - self._theta_start) > self._min_excursion
        if tick < self._win_from:
            return False
        self._win_lo = min(self._win_lo, theta_m_rad)
        self._win_hi = max(self._win_hi, theta_m_rad)
        return self._win_hi - self._win_lo > self._win_gate

    def offer(self) -> tuple[float, float] | None:
        """Offer the latest fit to the τ sentinel; the locked (τ̂, μ̂) [s] when it latches (the
        channel then stops), else None."""
        d = self._estimate
        st = self._sentinel.update(d.tau, d.valid and not self._rel > self._lock_rel)
        if not st.converged:
            return None
        self.stop()
        self.locked = True
        return cast(float, st.value), d.mu

    def offer_provisional(self) -> tuple[float, float] | None:
        """Safe mode, from stored samples: at rest the motor moves 3–10 mrad, and its stick-slip
        and encoder LSB leave a right fit a relative residual of 0.2–0.35 (no lock) and bias τ̂
        by +1–2 %. A fit that passes the looser gate, explains θm ``error_fit_reference_ratio``
        times better than the model in use and whose τ̂ is not at the edge of the searched range
        (τ_max minus the history transient) is offered to the provisional sentinel; its (τ̂, μ̂)
        [s] when it latches."""
        if self.state is not TauState.FROM_HISTORY:
            return None
        d = self._estimate
        rejects = self._ref_rel >= self._ref_ratio * self._rel  # the model in use
        inside = d.tau < self._prov_tau_max
        sp = self._provisional.update(d.tau, d.valid and rejects and inside)
        return (cast(float, sp.value), d.mu) if sp.converged else None

    # ---------------------------------------------------------------- fits

    def run_fit(self) -> DelayEstimate:
        """Run the due fit (O(N) for the exact fit) in this thread, between two steps; its
        result is offered to the τ sentinel from the next tick on (this tick too inline)."""
        self.wants_fit = False
        if not self.running:
            return DELAY_INVALID
        self.apply_fit_result(self._fit_job()())
        return self._estimate

    def take_fit_job(self) -> Callable[[], Any] | None:
        """The due fit as a closure over a snapshot (copies) of the samples and the warm start,
        to run in any thread or process (:class:`controller.fitting.FitRunner`), its result to be
        given to :meth:`apply_fit_result`; None when no fit is due. Clears ``wants_fit``."""
        if not self.wants_fit:
            return None
        self.wants_fit = False
        return self._fit_job() if self.running else None

    def _fit_job(self) -> Callable[[], tuple[int, Any]]:
        """Fit job tagged with the generation; it pickles, so it may run in another process."""
        return partial(_tagged, self._gen, self.estimator.fit_job())

    def apply_fit_result(self, result: tuple[int, Any]) -> None:
        """Install a result of a :meth:`take_fit_job` closure (tick thread, between two steps) as
        the inline fit would: offered to the τ sentinel from the next tick on. Results of an
        identification that has since been restarted, stopped or locked are dropped."""
        gen, outcome = result
        if gen != self._gen or not self.running:
            return
        self._estimate = self.estimator.apply(outcome)
        self._rel = outcome.rel_residual
        self._ref_rel = outcome.reference_rel
        if outcome.duration_s > 0.0:
            self.fit_durations_s.append(outcome.duration_s)
