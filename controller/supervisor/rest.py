"""Rest of the operator reference and of the plant signals, as the supervisor sees them (MATH.md
§9.4, §9.5): when a maneuver starts, and what the plant looks like at rest before it.

Units: angles [rad], torques [N·m], times [s], ticks of Ts.
"""

from __future__ import annotations

import math

from controller.identify import IdentifySettings
from controller.supervisor.error_detector import ewma_gain
from controller.supervisor.settings import RestartPolicy


class ManeuverDetector:
    """An operator maneuver starts when r leaves ±``deadband_rad`` around its anchor (the r it
    last left from) after a rest of at least ``rest_s``: identification then restarts."""

    __slots__ = ("_rest_min", "_deadband", "_min_move", "_anchor", "_ticks")

    def __init__(self, ts_s: float, rest_s: float, deadband_rad: float,
                 min_move_rad: float) -> None:
        """Ts, rest_s [s]; deadband_rad: reference deadband [rad]; min_move_rad: the smallest
        jump of r that is a maneuver when a stand-in reference is replaced."""
        self._rest_min = max(1, round(rest_s / ts_s))
        self._deadband = deadband_rad
        self._min_move = min_move_rad
        self._anchor = math.nan
        self._ticks = self._rest_min  # at rest since −∞ before the first tick

    @classmethod
    def from_policy(cls, ts_s: float, policy: RestartPolicy) -> ManeuverDetector:
        """The detector of hil.toml [supervisor] at Ts [s]."""
        return cls(ts_s, policy.rest_s, policy.reference_deadband_rad,
                   policy.min_motor_excursion_rad)

    @property
    def at_rest(self) -> bool:
        """r has been within the deadband of its anchor for at least ``rest_s``."""
        return self._ticks >= self._rest_min

    def update(self, r_rad: float) -> bool:
        """This tick's reference r [rad]; True when it starts a maneuver."""
        if abs(r_rad - self._anchor) > self._deadband:
            started = self.at_rest
            self._anchor = r_rad
            self._ticks = 0
            return started
        if self._anchor != self._anchor:  # first tick: nan anchor
            self._anchor = r_rad
        else:
            self._ticks += 1
        return False

    def take_over(self, r_rad: float) -> None:
        """The operator's reference r [rad] replaces a stand-in (a controller holding the arm
        where it found it until the first reference came). A jump smaller than ``min_move_rad``
        is not a maneuver (a few encoder LSB would start identifying on jitter, and its lock
        timeout would end the identification of the real move after it); a larger one (a
        console whose first reference is a move) is."""
        if abs(r_rad - self._anchor) < self._min_move:
            self._anchor = r_rad


class RestTracker:
    """EWMA (time constant ``average_s``) of θm* [rad], Γ̂ [N·m] and θm [rad], with θm's jitter
    variance [rad²] about its mean; frozen while identifying, so that a restart sees the rest
    before the maneuver. Averaging θm* keeps the gauge noise passed to it by D^α from setting the
    delay fit's zero; the jitter sets the motion-onset threshold."""

    __slots__ = ("_a", "u_rad", "theta_m_rad", "gauge_nm", "theta_m_var")

    def __init__(self, ts_s: float, average_s: float) -> None:
        """Ts and the averaging time constant [s]."""
        self._a = ewma_gain(average_s, ts_s)
        self.u_rad = math.nan
        self.theta_m_rad = math.nan
        self.gauge_nm = math.nan
        self.theta_m_var = 0.0

    @property
    def jitter_rms(self) -> float:
        """RMS of θm about its rest mean [rad]."""
        return math.sqrt(self.theta_m_var)

    def update(self, u_rad: float, theta_m_rad: float, gauge_nm: float, frozen: bool) -> None:
        """One tick of θm* = u, θm and Γ̂; the first one starts the means, even when frozen."""
        if self.u_rad != self.u_rad:
            self.u_rad = u_rad
            self.theta_m_rad = theta_m_rad
            self.gauge_nm = gauge_nm
            return
        if frozen:
            return
        a = self._a
        self.u_rad += a * (u_rad - self.u_rad)
        dev = theta_m_rad - self.theta_m_rad
        self.theta_m_rad += a * dev
        self.theta_m_var += a * (dev * dev - self.theta_m_var)
        self.gauge_nm += a * (gauge_nm - self.gauge_nm)


class MotionOnset:
    """Motion onset after a restart and the lock deadline it sets.

    Onset: |θm − its rest mean before the restart| above max(``base_threshold_rad`` (estimator.
    onset_threshold_lsb LSB), ``jitter_factor`` × rest jitter rms), since the gauge noise passed
    by D^α to θm* makes the motor jitter by several LSB at rest (the onset is found 60–100 ms
    after the move's first set point reaches the drive). The locks are late ``timeout_ticks``
    after the onset, or ``no_onset_timeout_ticks`` after the restart if none comes (τ_max more).
    """

    __slots__ = ("_base_rad", "_jitter_factor", "_timeout", "_no_onset_timeout",
                 "restart_tick", "tick", "threshold_rad", "_theta_rest")

    def __init__(self, base_threshold_rad: float, jitter_factor: float, timeout_ticks: int,
                 no_onset_timeout_ticks: int) -> None:
        self._base_rad = base_threshold_rad
        self._jitter_factor = jitter_factor
        self._timeout = timeout_ticks
        self._no_onset_timeout = no_onset_timeout_ticks
        self.restart_tick = 0
        self.tick: int | None = None  # onset tick since the last restart (None: not yet)
        self.threshold_rad = base_threshold_rad
        self._theta_rest = 0.0

    @classmethod
    def from_settings(cls, ident: IdentifySettings, policy: RestartPolicy) -> MotionOnset:
        """Onset gate and lock timeout of hil.toml [estimator] and [supervisor]."""
        timeout = max(1, round(policy.lock_timeout_s / ident.ts_s))
        return cls(ident.onset_threshold_rad, policy.onset_jitter_factor, timeout,
                   timeout + round(ident.tau_max_s / ident.ts_s))

    def restart(self, tick: int, rest: RestTracker) -> None:
        """A restart at ``tick``: the onset is measured from the rest of ``rest``."""
        self.restart_tick = tick
        self.tick = None
        self._theta_rest = rest.theta_m_rad
        self.threshold_rad = max(self._base_rad, self._jitter_factor * rest.jitter_rms)

    def update(self, tick: int, theta_m_rad: float) -> bool:
        """This tick's θm [rad]; True at the onset."""
        if self.tick is None and abs(theta_m_rad - self._theta_rest) > self.threshold_rad:
            self.tick = tick
            return True
        return False

    def late(self, tick: int) -> bool:
        """The locks are overdue at ``tick``."""
        if self.tick is not None:
            return tick - self.tick >= self._timeout
        return tick - self.restart_tick >= self._no_onset_timeout
