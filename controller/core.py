"""The per-tick controller on plain numbers: Smith predictor + adaptive supervisor (MATH.md §3–§7).

One :class:`ControllerCore` is what both the SIL loop and the bus controller process call, once per
2 ms tick (Ts = protocol.timing.TS_S):

    u = core.step(r_tip_rad, theta_m_rad, gauge_nm)

with r the operator's tip reference [rad], θm the encoder [rad] and Γ̂ the gauge [N·m] of this
tick; u = θm* [rad] is the motor set point to send. The predictor (:mod:`controller.smith`, §7)
computes u; the supervisor (:mod:`controller.supervisor`, §9.5) then sees (u as sent, θm as
received), so the delay estimator identifies the whole round trip, and retunes the predictor on
each lock (applied bumplessly at the start of the next tick). ``hold()`` is the output while the
sensors are stale, ``track()`` the one while the drive applies no set points.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from controller.smith import SmithPredictor
from controller.supervisor import Supervisor


class ControllerCore:
    """Whole controller of one rig: ``step(r, theta_m, gauge) -> theta_m_ref`` per tick."""

    __slots__ = ("smith", "supervisor", "_u", "_sp_step", "_sup_step")

    def __init__(self, smith: SmithPredictor, supervisor: Supervisor) -> None:
        """smith: the predictor; supervisor: built for that same predictor."""
        if supervisor.smith is not smith:
            raise ValueError("core: the supervisor must retune this core's predictor")
        self.smith = smith
        self.supervisor = supervisor
        self._u = math.nan
        self._sp_step = smith.step
        self._sup_step = supervisor.step

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float | None = None,
                    inline_fit: bool = True) -> ControllerCore:
        """Build from the parsed hil.toml; Ts [s] defaults to the rig tick. ``inline_fit=False``
        leaves the delay fits to the caller (``supervisor.wants_fit``, ``supervisor.run_fit()``)."""
        smith = SmithPredictor.from_config(cfg, ts_s)
        return cls(smith, Supervisor.from_config(cfg, smith, ts_s, inline_fit))

    def step(self, r_tip_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """One tick: tip reference [rad], encoder [rad], gauge [N·m] -> motor set point [rad]."""
        u = self._sp_step(r_tip_rad, theta_m_rad, gauge_nm)
        self._sup_step(r_tip_rad, theta_m_rad, gauge_nm, u)
        self._u = u
        return u

    def track(self, r_tip_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """A tick with the drive applying no set points (not ENABLED, controller.takeover):
        θm* = θm, where the drive holds the arm, so that enabling it moves nothing; the
        predictor starts again at rest at the next :meth:`step`, and the supervisor sees the
        held arm. Returns θm* [rad]."""
        u = self.smith.hold_at(theta_m_rad, gauge_nm)
        self._sup_step(r_tip_rad, theta_m_rad, gauge_nm, u)
        self._u = u
        return u

    def coast(self, ticks: int = 1) -> float:
        """Ticks whose sensors never came: the model advances with the held output and the
        supervisor counts the ticks (identification in progress is not fed; the loop is open:
        ``Supervisor.open_loop``). Returns θm*."""
        if self._u != self._u:
            return self._u
        for _ in range(ticks):
            self.smith.coast()
            self.supervisor.tick += 1
        self.supervisor.open_loop()
        return self._u

    def fill(self, r_tip_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """A tick whose sensors never came, with stand-in sensors (interpolated by the caller):
        the model advances with the held output, and the supervisor sees the stand-ins with that
        held output, which is what the drive applied for it (nothing was sent for that tick), so
        the estimators' time axis stays the plant's. Returns θm* (nan before the first step)."""
        if self._u != self._u:
            return self._u
        self.smith.coast()
        self._sup_step(r_tip_rad, theta_m_rad, gauge_nm, self._u)
        return self._u

    def hold(self) -> float:
        """The set point to send when the sensors are stale: the last output, nothing updated
        (nan before the first :meth:`step`: send nothing then)."""
        return self._u

    @property
    def lock_events(self) -> list[dict[str, Any]]:
        """Locks since start: {kind: 'omega'|'tau', tick, value, k|mu[, applied]}."""
        return self.supervisor.lock_events

    @property
    def restart_events(self) -> list[dict[str, Any]]:
        """Restarts since start: {reason: 'maneuver'|'error', tick}."""
        return self.supervisor.restart_events

    TRACE_FIELDS: ClassVar[tuple[str, ...]] = (
        "tip_estimate_rad", "omega_hat", "k_hat", "tau_hat", "mu_hat", "omega_ratio", "tau_ratio",
        "omega_locked", "tau_locked", "identifying")

    def trace_row(self) -> tuple[float, ...]:
        """The TRACE_FIELDS of this tick as floats: a cheap subset of :meth:`telemetry`."""
        sp, sup = self.smith, self.supervisor
        p = sp.params
        return (float(sp.y_meas), p.omega_rad_s, p.k_nm_per_rad, p.tau_s, p.mu_s,
                sup.omega_ratio, sup.tau_ratio, float(sup.omega_locked), float(sup.tau_locked),
                float(sup.identifying))

    def telemetry(self) -> dict[str, float | bool | int]:
        """Model in use (``*_hat``, kd, alpha), sentinel state since the last restart
        (``*_locked``, ``*_ratio``: S/|Z|, nan when not fed) and supervisor counters."""
        sp, sup = self.smith, self.supervisor
        p = sp.params
        return {
            "tick": sup.tick,
            "u_rad": float(self._u),
            "tip_estimate_rad": float(sp.y_meas),  # θm − Γ̂/k̂ (includes −χ/k̂)
            "tip_predicted_rad": float(sp.y_hat),
            "prediction_error_rad": float(sp.prediction_error),
            "prediction_error_rms_rad": sup.pe_rms,
            "omega_hat": float(p.omega_rad_s),
            "k_hat": float(p.k_nm_per_rad),
            "tau_hat": float(p.tau_s),
            "mu_hat": float(p.mu_s),
            "kd": float(p.kd),
            "alpha": float(p.alpha),
            "delay_ticks": sp.delay_samples,
            "omega_locked": sup.omega_locked,
            "tau_locked": sup.tau_locked,
            "omega_ratio": float(sup.omega_ratio),
            "tau_ratio": float(sup.tau_ratio),
            "identifying": sup.identifying,
            "safe_mode": sup.safe,
            "provisional_model": sup.provisional,  # τ* from stored samples, Kd reduced (safe)
            "onset_threshold_rad": sup.onset_threshold_rad,
            "restarts": sup.restarts,
            "locks": len(sup.lock_events),
            "timeouts": sup.timeouts,
            "tuning_errors": sup.tuning_errors,
            "adaptive": sup.settings.adaptive,
        }
