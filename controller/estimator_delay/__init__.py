"""Delay estimators: θm/θm* = M_μ(s)·e^(−τs), M_μ = 1/(1+μs)² (MATH.md §1, §3; paper eqs. 5–12).

Both estimators keep one contract (:class:`DelayEstimator`): ``update(theta_ref_rad, theta_m_rad)``
stores or accumulates one sample in O(1) (θm* the motor command, θm the encoder, both [rad]);
``fit() -> DelayEstimate`` (τ [s], μ [s], valid) is run by the caller every ``fit_every_ticks``,
or as ``fit_job()`` (a closure to run in any thread) and ``apply(outcome)``. Neither estimates
anything before the motor has moved (|θm − θm(0)| > ``onset_threshold_rad``): τ is unknowable
before onset.

* :mod:`.pade` — estimator 1 in its corrected, identifiable 4-parameter form (MATH.md §3).
  Exact only on a Padé plant.
* :mod:`.exact` — the recommended output-error fit with the exact dead time, which can also
  start from stored samples (MATH.md §9.5); its fit problem is in :mod:`.fit`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import ClassVar, Protocol

from controller.estimator_delay.exact import ExactDelayEstimator
from controller.estimator_delay.fit import (
    INVALID,
    MU_BOUNDS_S,
    NOT_EXCITED,
    DelayEstimate,
    FitOutcome,
    free_response_basis,
    grid_delay,
    grid_delay_scored,
    motor_foh_filter,
    simulate_delayed_motor,
)
from controller.estimator_delay.pade import PadeDelayEstimator, gauss_newton_tau_mu, scaled_solve

__all__ = [
    "INVALID", "MU_BOUNDS_S", "NOT_EXCITED", "DelayEstimate", "DelayEstimator",
    "ExactDelayEstimator", "FitOutcome", "PadeDelayEstimator", "free_response_basis",
    "gauss_newton_tau_mu", "grid_delay", "grid_delay_scored", "make_delay_estimator",
    "motor_foh_filter", "scaled_solve", "simulate_delayed_motor",
]


class DelayEstimator(Protocol):
    """Common contract of both delay estimators."""

    starts_from_history: ClassVar[bool]  # :meth:`start_from_history` works (needs no rest)
    onset_threshold_rad: float  # motion-onset gate |θm − θm(0)| [rad]
    last: DelayEstimate
    excited: bool
    fit_durations_s: list[float]

    def update(self, theta_ref_rad: float, theta_m_rad: float) -> None:
        """Store or accumulate one sample (θm* [rad], θm [rad]); O(1)."""

    def fit(self) -> DelayEstimate:
        """Fit (τ, μ) to the samples since the start (= ``apply(fit_job()())``)."""

    def fit_job(self) -> Callable[[], FitOutcome]:
        """The fit as a picklable closure over a snapshot of the samples, to run in any thread
        or process (an O(1) fit may run at once and return its outcome)."""

    def apply(self, outcome: FitOutcome) -> DelayEstimate:
        """Install the outcome of a :meth:`fit_job` closure; return its estimate."""

    def reset(self, mu0: float | None = None) -> None:
        """Forget all samples and fit durations (rest at the next sample); ``mu0`` [s] is the
        prior μ of the next fits, where the estimator uses one."""

    def start_from_history(
        self, ref: Sequence[float], meas: Sequence[float], score_from: int,
        max_rel_residual: float | None = None, reference: tuple[float, float] | None = None,
        min_contrast: float = 0.0,
    ) -> None:
        """Restart from stored samples (θm* [rad], θm [rad]) instead of rest (MATH.md §9.5),
        scoring those from ``score_from`` on (fits below ``min_contrast`` are ambiguous: invalid);
        only when ``starts_from_history``."""


def make_delay_estimator(
    method: str,
    ts: float,
    onset_threshold_rad: float,
    tau_max: float = 1.5,
    mu0: float = 0.03,
    cond_max: float = 1e13,
    input_hold: str = "foh",
    noise_std_rad: float = 0.0,
    max_rel_residual: float = 0.05,
) -> DelayEstimator:
    """Build the delay estimator named by ``method``: "exact" (output error, fits with a relative
    residual above ``max_rel_residual`` rejected: hil.toml estimator.oe_max_rel_residual) or
    "pade"."""
    if method == "exact":
        return ExactDelayEstimator(
            ts, tau_max, mu0, onset_threshold_rad, input_hold,
            max_rel_residual=max_rel_residual, noise_std_rad=noise_std_rad,
        )
    if method == "pade":
        return PadeDelayEstimator(ts, cond_max, onset_threshold_rad)
    raise ValueError(f"estimator.delay_method must be 'exact' or 'pade', got {method!r}")
