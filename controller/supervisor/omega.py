"""The ω identification channel of the supervisor (MATH.md §4, §5, §9.4): estimator 2 (ŵ, k̂ from
θm [rad] and Γ̂ [N·m]), its sentinel and its excitation gates; ω [rad/s], k [N·m/rad].
"""

from __future__ import annotations

from typing import cast

from controller.estimator_frequency import FrequencyEstimator
from controller.identify import IdentifySettings
from controller.supervisor.modes import OmegaState

_RUNNING = OmegaState.RUNNING  # compared every tick: a global reads faster than an Enum member


class OmegaChannel:
    """Estimator 2 and its sentinel between two restarts.

    Estimator 2 is free of initial conditions (§4), so it restarts anywhere: at the motion onset
    (``estimator.frequency_start = "onset"``) or at the restart ("start"), at once after an error
    trigger (the mismatch is the excitation). Its sentinel is fed only after the onset (never lock
    at rest) and only valid estimates taken once |Γ̂ − rest mean| has exceeded
    ``min_gauge_excursion_nm`` (smaller moves, stick-slip twitches, locked ω 1–3 % off). The
    sentinel's lock latches and stops the estimator.
    """

    __slots__ = ("_estimator", "_sentinel", "_at_start", "_gauge_gate", "_excited", "state",
                 "locked")

    def __init__(self, ident: IdentifySettings, min_gauge_excursion_nm: float) -> None:
        """ident: Ts, cond_max, ω sentinel and start; the gauge excursion gate [N·m]."""
        self._estimator = FrequencyEstimator(ident.ts_s, ident.cond_max)
        self._sentinel = ident.omega_sentinel.build()
        self._at_start = ident.frequency_start == "start"
        self._gauge_gate = min_gauge_excursion_nm
        self._excited = False
        self.state = OmegaState.IDLE
        self.locked = False  # ω locked since the last restart

    @property
    def pending(self) -> bool:
        """ω not locked (nor timed out) since the last restart."""
        return self.state is not OmegaState.IDLE

    @property
    def running(self) -> bool:
        """Estimator 2 is fed this tick."""
        return self.state is _RUNNING

    @property
    def ratio(self) -> float:
        """S/|Z| of the sentinel since the last restart (nan when not fed)."""
        return self._sentinel.state.ratio

    def restart(self, excited: bool = False) -> None:
        """Reset estimator 2 and the sentinel; start now if ``excited`` (error trigger: its gauge
        gate counts as passed) or with ``frequency_start = "start"``, else at the onset."""
        self._estimator.reset()
        self._sentinel.reset()
        self.locked = False
        self._excited = excited
        self.state = OmegaState.RUNNING if excited or self._at_start else OmegaState.WAITING

    def onset(self) -> None:
        """The motor has started moving: start a waiting estimator."""
        if self.state is OmegaState.WAITING:
            self.state = OmegaState.RUNNING

    def stop(self) -> None:
        """Stop without a lock (timeout)."""
        self.state = OmegaState.IDLE

    def update(self, theta_m_rad: float, gauge_nm: float, gauge_rest_nm: float,
               after_onset: bool) -> tuple[float, float] | None:
        """Feed one tick (θm, Γ̂, the rest mean of Γ̂); the locked (ŵ, k̂) when the sentinel
        latches (the channel then stops), else None."""
        est = self._estimator.update(theta_m_rad, gauge_nm)
        if not self._excited:
            self._excited = abs(gauge_nm - gauge_rest_nm) > self._gauge_gate
        if not after_onset:  # excitation gate: never lock at rest
            return None
        st = self._sentinel.update(est.omega, est.valid and self._excited)
        if not st.converged:
            return None
        self.state = OmegaState.IDLE
        self.locked = True
        return cast(float, st.value), est.k
