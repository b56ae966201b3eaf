"""Adaptive supervisor: online identification, restart policy and retuning (MATH.md §3–§7, §9.5).

Per tick it sees the operator reference r, the encoder θm [rad], the gauge Γ̂ [N·m] and the motor
set point θm* = u [rad] just sent. It identifies ŵ, k̂ (:class:`OmegaChannel`, §4) and τ̂, μ̂
(:class:`TauChannel`, §3), restarts both at each operator maneuver (:class:`ManeuverDetector`)
and when the prediction error says the plant changed (:class:`ErrorDetector`) or, at rest, the
stored samples say the delay did (:class:`DelayMonitor`), re-identifying τ from stored samples
then (:class:`InputHistory`), and retunes the Smith predictor (§6 eq. 32 by
hil.toml [tuning], §7) on each lock; safe mode (:class:`ModelTrust`) detunes Kd while τ* is in
doubt. The rules: MATH.md §9.5 (pitfall 5), and in detail the docstrings of the classes that
implement them.

Units: angles [rad], torques [N·m], ω [rad/s], times [s]; ``tick`` counts calls of :meth:`step`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from controller.estimator_delay import INVALID as DELAY_INVALID
from controller.estimator_delay import DelayEstimate
from controller.supervisor.error_detector import ErrorDetector
from controller.supervisor.history import InputHistory
from controller.supervisor.modes import ModelTrust, OmegaState, TauState, Trust
from controller.supervisor.monitor import DelayMonitor, is_check
from controller.supervisor.omega import OmegaChannel
from controller.supervisor.readings import SupervisorReadings
from controller.supervisor.rest import ManeuverDetector, MotionOnset, RestTracker
from controller.supervisor.retune import Retuner
from controller.supervisor.settings import Retunable, SupervisorSettings
from controller.supervisor.tau import TauChannel

MAX_EVENTS = 1000  # lock and restart events kept (the oldest are dropped)
_OMEGA_IDLE, _TAU_IDLE = OmegaState.IDLE, TauState.IDLE  # read per tick: globals read faster


def _append(events: list[dict[str, Any]], event: dict[str, Any]) -> None:
    """Append, keeping the last MAX_EVENTS entries (a bus process runs for days)."""
    events.append(event)
    if len(events) > MAX_EVENTS:
        del events[0]


class Supervisor(SupervisorReadings):
    """Identification, restart policy and retuning; ``step(r, theta_m, gauge, u)`` per tick.
    The model in use is kept until the new locks; late locks (:class:`MotionOnset`) stop what
    is left of an identification."""

    def __init__(self, settings: SupervisorSettings, smith: Retunable,
                 inline_fit: bool = True) -> None:
        """settings: see :class:`SupervisorSettings`; smith: the predictor to retune;
        inline_fit: run the due delay fit inside :meth:`step` (else call :meth:`run_fit`)."""
        self.settings = settings
        self.smith = smith
        self.inline_fit = inline_fit
        ident, pol = settings.identify, settings.policy
        ts = self.ts_s = ident.ts_s
        self._omega = OmegaChannel(ident, pol.min_gauge_excursion_nm)
        self._tau = TauChannel(settings)
        self._detector = ErrorDetector.from_policy(ts, float(smith.params.omega_rad_s), pol,
                                                   pol.restart_on_error and settings.adaptive)
        self._maneuver = ManeuverDetector.from_policy(ts, pol)
        self._rest = RestTracker(ts, pol.rest_average_s)
        self._onset = MotionOnset.from_settings(ident, pol)
        self._monitor = DelayMonitor(settings)
        self._history = InputHistory.for_fits(ident, settings.oe_history_transient_s
                                              + self._monitor.window_ticks(settings) * ts)
        self._trust = ModelTrust()
        self._retuner = Retuner(smith, settings)
        self.lock_events: list[dict[str, Any]] = []
        self.restart_events: list[dict[str, Any]] = []
        self.provisional_events: list[dict[str, Any]] = []
        self.tick = self.restarts = self.timeouts = 0

    @classmethod
    def from_config(cls, cfg: dict[str, Any], smith: Retunable, ts_s: float | None = None,
                    inline_fit: bool = True) -> Supervisor:
        """Build from the parsed hil.toml for the given predictor."""
        return cls(SupervisorSettings.from_config(cfg, ts_s), smith, inline_fit)

    # ---------------------------------------------------------------- state, read only

    @property
    def identifying(self) -> bool:
        """An identification is in progress: ω not yet locked or τ still running."""
        return (self._omega.state is not _OMEGA_IDLE
                or self._tau.state is not _TAU_IDLE)  # per tick: no nested properties

    @property
    def safe(self) -> bool:
        """Safe mode: Kd detuned after an error trigger at rest (provisional model or not)."""
        return self._trust.mode is not Trust.NORMAL

    @property
    def provisional(self) -> bool:
        """Safe mode with a provisional τ* from stored samples in use."""
        return self._trust.mode is Trust.PROVISIONAL

    @property
    def prelock(self) -> bool:
        """The pre-lock tuning is in force (docs/prelock.md): enabled, not in safe mode, and ω and τ
        not both locked since the start or the last error restart."""
        return (self.settings.tuning.prelock is not None and not self._trust.identified
                and self._trust.mode is Trust.NORMAL)

    @property
    def omega_locked(self) -> bool:
        """ω locked since the last restart."""
        return self._omega.locked

    @property
    def tau_locked(self) -> bool:
        """τ locked since the last restart of the τ identification."""
        return self._tau.locked

    @property
    def window_fit(self) -> bool:
        """The τ identification in progress runs on stored samples (error trigger, §9.5)."""
        return self._tau.state is TauState.FROM_HISTORY

    @property
    def error_armed(self) -> bool:
        """The prediction-error detector may trigger a restart at this tick."""
        return self._detector.armed(self.tick, not (self.identifying or self.safe))

    @property
    def wants_fit(self) -> bool:
        """A delay fit or check is due (:meth:`run_fit`, :meth:`take_fit_job`)."""
        return self._tau.wants_fit or self._monitor.wants_fit

    @property
    def delay_checks(self) -> int:
        """Checks of the delay in use at rest so far (:class:`DelayMonitor`)."""
        return self._monitor.checks

    # ---------------------------------------------------------------- per tick

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float, u_rad: float) -> None:
        """One tick: reference r, encoder θm, gauge Γ̂ of this tick and the set point u sent."""
        if self._maneuver.update(r_rad) and self.tick > 0:
            self._restart_maneuver()
        self._rest.update(u_rad, theta_m_rad, gauge_nm, self.identifying)
        if self._detector.update(self.smith.prediction_error) and self.error_armed:
            self._restart_error()
        self._monitor.update(self.error_armed and self._maneuver.at_rest, self._detector.rms)
        if self._monitor.wants_fit and self.inline_fit:
            self.run_fit()
        if self.identifying:
            self._identify(theta_m_rad, gauge_nm, u_rad)
        self._history.push(u_rad, theta_m_rad)
        self.tick += 1

    def open_loop(self) -> None:
        """The loop is open this tick (sensors missing): see :meth:`ErrorDetector.open_loop`."""
        self._detector.open_loop(self.tick)

    def take_over_reference(self, r_rad: float) -> None:
        """The operator's reference replaces a stand-in (:meth:`ManeuverDetector.take_over`)."""
        self._maneuver.take_over(r_rad)

    def _identify(self, theta_m: float, gauge: float, u: float) -> None:
        """Run the active channels for this tick; handle locks and timeouts."""
        if self._onset.update(self.tick, theta_m):
            self._omega.onset()
        if self._tau.running:
            self._tau.update(u, theta_m, self.tick, self.tick - self._onset.restart_tick,
                             self.inline_fit)
            lock = self._tau.offer()
            if lock is not None:
                self._lock_tau(*lock)
            elif self._trust.mode is Trust.SAFE:
                found = self._tau.offer_provisional()
                if found is not None:
                    self._set_provisional(*found)
        if self._omega.running:
            lock = self._omega.update(theta_m, gauge, self._rest.gauge_nm,
                                      self._onset.tick is not None)
            if lock is not None:
                self._lock_omega(*lock)
        if self.identifying and self._onset.late(self.tick):
            self.timeouts += 1  # stop what is left; the model in use is kept
            self._omega.stop()
            self._tau.stop()

    # ---------------------------------------------------------------- delay fits

    def run_fit(self) -> DelayEstimate:
        """Run the due delay fit (:meth:`TauChannel.run_fit`) or check in this thread."""
        if self._tau.wants_fit or not self._monitor.wants_fit:
            return self._tau.run_fit()
        if (job := self.take_fit_job()) is not None:
            self.apply_fit_result(job())
        return DELAY_INVALID

    def take_fit_job(self) -> Callable[[], Any] | None:
        """The due delay fit (:meth:`TauChannel.take_fit_job`) or check of the delay in use
        (:meth:`DelayMonitor.take_job`) as a job for any thread."""
        if self._tau.wants_fit or not self._monitor.wants_fit:
            return self._tau.take_fit_job()
        p = self.smith.params
        return self._monitor.take_job(*self._history.samples(), (float(p.tau_s), float(p.mu_s)))

    def apply_fit_result(self, result: Any) -> None:
        """Install a job's result in the tick thread (:meth:`TauChannel.apply_fit_result`); a
        check that says the delay changed is an error trigger, if the detector is still armed."""
        if not is_check(result):
            self._tau.apply_fit_result(result)
        elif self._monitor.changed(result) and self.error_armed:
            self._restart_error()

    # ---------------------------------------------------------------- restarts

    def _begin(self, reason: str) -> None:
        """Every restart: count it, measure the onset from the rest, hold the detector off."""
        self.restarts += 1
        _append(self.restart_events, {"reason": reason, "tick": self.tick})
        self._onset.restart(self.tick, self._rest)
        self._detector.hold_off(self.tick)

    def _restart_maneuver(self) -> None:
        """New operator maneuver after a rest (MATH.md §9.5): restart both channels, τ from the
        rest before it. In safe mode the link may still vibrate (the motor is not at rest): a τ
        fit from stored samples still running since the error trigger goes on (the maneuver adds
        excitation), else one starts, scored from the maneuver start."""
        keep = self.safe and self._tau.state is TauState.FROM_HISTORY
        from_history = (self.safe and not keep and self._tau.starts_from_history
                        and len(self._history) > 0)
        if self.safe and self.settings.tuning.prelock is not None:
            self._trust.mode = Trust.NORMAL  # moving: the pre-lock tuning, not a detuned Kd
            self._retune()
        self._begin("maneuver")
        self._omega.restart()
        if from_history:
            self._start_from_history(after_error=False)
        elif not keep:
            self._tau.restart_from_rest(float(self.smith.params.mu_s), self._onset.threshold_rad,
                                        self._rest.theta_m_rad,
                                        (self._rest.u_rad, self._history.last_theta_m))

    def _start_from_history(self, after_error: bool) -> None:
        """(Re)start τ from the stored samples (:meth:`TauChannel.restart_from_history`)."""
        ref, meas = self._history.samples()
        p = self.smith.params
        self._tau.restart_from_history(ref, meas, self.tick, (float(p.tau_s), float(p.mu_s)),
                                       after_error)

    def _restart_error(self) -> None:
        """The prediction error says the plant changed (MATH.md §9.5): restart estimator 2 now
        (the mismatch is the excitation) and re-identify τ, μ from stored samples (the loop's own
        actions excite θm* → θm). If r is at rest, safe mode (:class:`ModelTrust`) detunes Kd at
        once (:class:`Retuner`)."""
        at_rest = self._maneuver.at_rest
        self._begin("error")
        self._onset.tick = self.tick  # in motion already
        self._omega.restart(excited=True)
        if self._tau.starts_from_history and len(self._history) > 0:
            self._start_from_history(after_error=True)
        self._trust.error_trigger(at_rest)
        if at_rest or self.settings.tuning.prelock is not None:
            self._retune()  # safe mode's Kd, or in motion the pre-lock tuning until both relock

    # ---------------------------------------------------------------- locks and retune

    def _set_provisional(self, tau: float, mu: float) -> None:
        """Safe mode: give the predictor the provisional τ̂ (:meth:`TauChannel.offer_provisional`)
        with the provisional Kd until the τ lock; not a lock."""
        self._trust.mode = Trust.PROVISIONAL  # before the retune: it sets the Kd factor
        ev: dict[str, Any] = {"tick": self.tick, "tau": tau, "mu": mu,
                              "onset_tick": self.onset_tick}
        ev["applied"] = applied = self._retune(tau=tau, mu=mu)
        if not applied:
            self._trust.mode = Trust.SAFE
        _append(self.provisional_events, ev)

    def _lock_tau(self, tau: float, mu: float) -> None:
        self._trust.tau_lock()
        self._lock({"kind": "tau", "tick": self.tick, "value": tau, "mu": mu}, tau=tau, mu=mu)

    def _lock_omega(self, omega: float, k: float) -> None:
        self._trust.omega_lock(self._tau.locked)
        self._lock({"kind": "omega", "tick": self.tick, "value": omega, "k": k},
                   omega=omega, k=k)

    def _lock(self, event: dict[str, Any], **new: float) -> None:
        """Record a lock event and retune with its values: with the performance tuning once ω and
        τ are both identified (docs/prelock.md)."""
        kind = event["kind"]
        event["onset_tick"] = self.onset_tick
        event["applied"] = applied = self._retune(self._trust.identified_with(kind), **new)
        if applied:
            self._trust.applied(kind)
        _append(self.lock_events, event)

    def _retune(self, identified: bool = False, **new: float) -> bool:
        """Retune (:class:`Retuner`; the pre-lock tuning unless ``identified``); on success
        re-aim and hold off the error detector."""
        omega = self._retuner.retune(self._trust.mode, identified, **new)
        if omega is None:
            return False
        self._detector.set_omega(omega)
        self._detector.hold_off(self.tick)
        return True
