"""Retuning of the Smith predictor at a lock (MATH.md §6 eq. 32 by hil.toml [tuning], §7, §9.5;
the pre-lock tuning: docs/prelock.md).

ω [rad/s], k [N·m/rad], τ, μ [s]; Kd, α and F's Tf as :class:`controller.tuning.Tunings` gives
them: the pre-lock tuning until the model is identified, then the performance one.
"""

from __future__ import annotations

from controller.supervisor.modes import Trust
from controller.supervisor.settings import Retunable, SupervisorSettings


class Retuner:
    """Gives the predictor the new values (the others as in use), with (α, Kd, F) from the
    tunings at ŵ, bumplessly via ``SmithPredictor.retune``: the pre-lock tuning (if enabled) while
    the model is not ``identified`` (ω and τ locked since the start or the last error restart)
    and not in safe mode, else the performance one, which safe mode detunes (its factors are made
    for it). With ``smith.adaptive = false`` nothing is retuned (the estimators still run, for
    telemetry), so the tuning built in stays. In safe mode Kd is multiplied by
    ``error_kd_factor``: with τ* wrong by ≥ 0.1 s every Kd > 0 makes the link mode grow (σ = +0.2
    … +1 1/s for Kd × 0.1 … 1), Kd = 0 leaves it as it is; with a provisional τ* by
    ``error_provisional_kd_factor`` (0.5 damps the link for τ* errors within ±5 %, σ ≤ −0.26 1/s).
    """

    __slots__ = ("smith", "_settings", "errors")

    def __init__(self, smith: Retunable, settings: SupervisorSettings) -> None:
        self.smith = smith
        self._settings = settings
        self.errors = 0  # tuning rule or predictor refused the values

    def retune(self, trust: Trust, identified: bool, **new: float) -> float | None:
        """Retune with ``new`` (omega, k, tau, mu) and the tuning ``identified`` selects; the ŵ in
        use then [rad/s], None when not applied (not adaptive, or out of the predictor's range:
        the model is kept)."""
        s = self._settings
        if not s.adaptive:
            return None
        p = self.smith.requested  # a retune of this tick not yet applied included
        omega = new.get("omega", p.omega_rad_s)
        tau = new.get("tau", p.tau_s)
        mu = new.get("mu", p.mu_s)
        k = new.get("k", p.k_nm_per_rad)
        try:
            performance = identified or trust is not Trust.NORMAL
            alpha, kd, tf, order, reference = s.tuning.gains(omega, performance)
        except ValueError:  # paper rule with ŵ ≥ ωc: keep the gains in use
            self.errors += 1
            alpha, kd, tf, order, reference = (p.alpha, p.kd, p.filter_tf_s, p.filter_order,
                                               p.reference)
        if trust is Trust.SAFE:
            kd *= s.policy.error_kd_factor
        elif trust is Trust.PROVISIONAL:
            kd *= s.policy.error_provisional_kd_factor
        try:
            self.smith.retune(omega, tau, mu, kd, alpha, k=k, tf=tf, order=order,
                              reference=reference)
        except ValueError:  # out of the predictor's range (e.g. τ̂ > max_delay_s)
            self.errors += 1
            return None
        return omega
