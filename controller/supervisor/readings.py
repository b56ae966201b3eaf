"""Read-only figures of the supervisor for telemetry and traces: the prediction error, the
sentinels' ratios, the motion onset, refused retunes and fit durations. A mixin of
:class:`controller.supervisor.supervisor.Supervisor`, whose channels it reads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.supervisor.error_detector import ErrorDetector
    from controller.supervisor.omega import OmegaChannel
    from controller.supervisor.rest import MotionOnset
    from controller.supervisor.retune import Retuner
    from controller.supervisor.tau import TauChannel


class SupervisorReadings:
    """Properties over the supervisor's channels (``_detector``, ``_omega``, ``_tau``,
    ``_onset``, ``_retuner``)."""

    __slots__ = ()
    _detector: ErrorDetector
    _omega: OmegaChannel
    _tau: TauChannel
    _onset: MotionOnset
    _retuner: Retuner

    @property
    def pe_rms(self) -> float:
        """RMS of the high-passed prediction error over ``error_window_s`` [rad]."""
        return self._detector.rms

    @property
    def omega_ratio(self) -> float:
        """S/|Z| of the ω sentinel since the last restart (nan when not fed)."""
        return self._omega.ratio

    @property
    def tau_ratio(self) -> float:
        """S/|Z| of the τ sentinel since the last restart (nan when not fed)."""
        return self._tau.ratio

    @property
    def onset_tick(self) -> int | None:
        """Tick of the motion onset since the last restart (None: not yet)."""
        return self._onset.tick

    @property
    def onset_threshold_rad(self) -> float:
        """Motion-onset threshold of the last restart [rad]."""
        return self._onset.threshold_rad

    @property
    def tuning_errors(self) -> int:
        """Retunes the tuning rule or the predictor refused."""
        return self._retuner.errors

    @property
    def fit_durations_s(self) -> list[float]:
        """Durations of the delay fits of the current (or last) identification [s]."""
        return self._tau.fit_durations_s
