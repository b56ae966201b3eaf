"""Exact-delay output-error estimator of θm/θm* = M_μ(s)·e^(−τs) (MATH.md §3, §9.5; recommended).

Stores the samples (θm* the motor command, θm the encoder, both [rad]) since its start and fits
(τ, μ) [s] to all of them, O(N) per fit (:mod:`controller.estimator_delay.fit`). It assumes rest
for more than τ before the start, or (:meth:`ExactDelayEstimator.start_from_history`, MATH.md §9.5)
starts from stored samples: those before ``score_from`` are input history only, the later ones are
scored with a free offset and initial motor response, so it needs no rest and ignores whatever the
motor did before (a held set point, a drive fault). Invalid before the motor has moved
(``onset_threshold_rad``). :meth:`ExactDelayEstimator.fit_job` snapshots the samples and the warm
start into a closure (any thread or process) returning a :class:`FitOutcome`, which
:meth:`ExactDelayEstimator.apply` installs. Fit durations [s] (time.perf_counter, cost reporting
only) are kept in ``fit_durations_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import ClassVar

import numpy as np

from controller.estimator_delay.fit import (
    INVALID,
    MU_BOUNDS_S,
    NOT_EXCITED,
    DelayEstimate,
    FitOutcome,
    OeProblem,
    ready_job,
)


class ExactDelayEstimator:
    """Output-error fit of (τ, μ) with the exact dead time (MATH.md §3, recommended)."""

    starts_from_history: ClassVar[bool] = True

    def __init__(
        self,
        ts: float,
        tau_max: float,
        mu0: float,
        onset_threshold_rad: float,
        input_hold: str = "foh",
        max_rel_residual: float = 0.05,
        noise_std_rad: float = 0.0,
    ) -> None:
        """ts [s]; tau_max: grid upper bound [s]; mu0: prior μ [s]; onset gate [rad];
        input_hold: "zoh" (subtract Ts/2 from the fitted delay) or "foh";
        noise_std_rad: θm noise std discounted by the residual gate (LSB/√12 for an encoder)."""
        if input_hold not in ("zoh", "foh"):
            raise ValueError(f"input_hold must be 'zoh' or 'foh', got {input_hold!r}")
        self.ts = ts
        self.tau_max = tau_max
        self.mu0 = min(max(mu0, MU_BOUNDS_S[0]), MU_BOUNDS_S[1])
        self.onset_threshold_rad = onset_threshold_rad
        self.input_hold = input_hold
        self._max_rel_default = max_rel_residual
        self.max_rel_residual = max_rel_residual
        self.noise_var = noise_std_rad * noise_std_rad
        self.fit_durations_s: list[float] = []
        self.reset()

    def reset(self, mu0: float | None = None) -> None:
        """Forget all samples, the warm start and the fit durations (the system must be at rest at
        the next sample); ``mu0`` [s] replaces the grid-search μ (e.g. the current μ* in closed
        loop)."""
        if mu0 is not None:
            self.mu0 = min(max(mu0, MU_BOUNDS_S[0]), MU_BOUNDS_S[1])
        self._ref: list[float] = []
        self._meas: list[float] = []
        self._p: tuple[float, float] | None = None
        self._first_moving: int | None = None
        self._score_from = 0
        self._reference: tuple[float, float] | None = None
        self._min_contrast = 0.0
        self.max_rel_residual = self._max_rel_default
        self.fit_durations_s.clear()
        self.excited = False
        self.rel_residual = math.nan
        self.last = INVALID

    def start_from_history(
        self, ref: Sequence[float], meas: Sequence[float], score_from: int,
        max_rel_residual: float | None = None, reference: tuple[float, float] | None = None,
        min_contrast: float = 0.0,
    ) -> None:
        """Restart (as :meth:`reset`, μ0 kept) from stored samples (θm* [rad], θm [rad]) instead
        of rest (MATH.md §9.5): samples before ``score_from`` (which may lie beyond the history,
        in samples still to come) are input history only; later ones are scored, with a free
        offset and initial motor response. Give at least τ_max of history before
        ``score_from`` (plus ~5μ, the memory of M_μ).
        ``max_rel_residual`` replaces the residual gate until the next reset; the fits also report
        the relative residual of ``reference`` = (τ, μ) [s] (e.g. the model in use), and a fit
        whose delay contrast (:func:`controller.estimator_delay.fit.delay_contrast`) is below
        ``min_contrast`` is invalid (0: not checked)."""
        if len(ref) != len(meas) or len(ref) == 0 or score_from < 1:
            raise ValueError("start_from_history: equal, non-empty histories and score_from >= 1")
        self.reset()
        self._score_from = score_from
        self._reference = reference
        self._min_contrast = min_contrast
        if max_rel_residual is not None:
            self.max_rel_residual = max_rel_residual
        for r, m in zip(ref, meas, strict=True):
            self.update(r, m)

    def update(self, theta_ref_rad: float, theta_m_rad: float) -> None:
        """Store one sample (θm* [rad], θm [rad]); O(1)."""
        self._ref.append(theta_ref_rad)
        self._meas.append(theta_m_rad)
        n = len(self._meas)
        if self._score_from:  # history: excited once θm leaves its first scored value
            if n <= self._score_from:
                return
            dev = abs(theta_m_rad - self._meas[self._score_from])
        else:
            dev = abs(theta_m_rad - self._meas[0])
            if self._first_moving is None and dev > 0.0:
                self._first_moving = n - 1
        if dev > self.onset_threshold_rad:
            self.excited = True

    def fit_job(self) -> Callable[[], FitOutcome]:
        """A picklable callable over a snapshot (copies) of the samples and the warm start that
        runs the fit of all samples so far in any thread or process; install its outcome with
        :meth:`apply`."""
        if not self.excited:
            return ready_job(NOT_EXCITED)
        u = np.array(self._ref) - self._ref[0]
        y = np.array(self._meas)
        s = self._score_from
        if s:
            moving = len(y) - s
        else:
            y = y - y[0]
            moving = len(y) - (self._first_moving or 0)
        problem = OeProblem(u, y, s, self._p, self.mu0, self.ts, self.tau_max,
                            self.max_rel_residual, self.noise_var * moving,
                            self.input_hold == "zoh", self._reference, self._min_contrast)
        return problem.solve

    def apply(self, outcome: FitOutcome) -> DelayEstimate:
        """Install a fit outcome (warm start, residual, duration); returns its estimate."""
        if not outcome.excited:
            self.last = INVALID
            return INVALID
        self.fit_durations_s.append(outcome.duration_s)
        self._p = outcome.warm
        self.rel_residual = outcome.rel_residual
        self.last = outcome.estimate
        return outcome.estimate

    def fit(self) -> DelayEstimate:
        """Fit (τ, μ) to all samples since the start; O(N). Invalid before onset."""
        return self.apply(self.fit_job()())
