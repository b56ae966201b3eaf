"""Estimator 1, corrected Padé form (MATH.md §3; paper eqs. 5–12): τ, μ of θm/θm* = M_μ e^(−τs).

With the first-order Padé e^(−τs) ≈ (1 − τs/2)/(1 + τs/2) the identifiable 4-parameter relation
τμ²·α1 + μ(μ+τ)·β1 + μ·γ1 + τ·λ1 = σ1 is solved by linear least squares with column scaling (and
a conditioning check), then the structured Gram-weighted Gauss–Newton recovers (τ, μ) from
(θ̂4, θ̂3). θm(0) is subtracted from both θm and θm* (σ1 contains P0, so they must share their
zero): the estimator needs rest at its start. Exact only on a Padé plant (MATH.md §9.2).
Units: θm*, θm [rad]; τ, μ, Ts [s]; O(1) per sample and per fit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import ClassVar

import numpy as np

from controller.estimator_delay.fit import INVALID, DelayEstimate, FitOutcome, ready_job
from controller.operators import Chain


def _pade_f(tau: float, mu: float) -> np.ndarray:
    """Structured parameter vector f(τ, μ) = [τμ², μ(μ+τ), μ, τ]."""
    return np.array([tau * mu * mu, mu * (mu + tau), mu, tau])


def _pade_jac(tau: float, mu: float) -> np.ndarray:
    """∂f/∂(τ, μ), shape (4, 2)."""
    return np.array([[mu * mu, 2.0 * tau * mu], [mu, 2.0 * mu + tau], [0.0, 1.0], [1.0, 0.0]])


def gauss_newton_tau_mu(
    gram: np.ndarray, rhs: np.ndarray, tau: float, mu: float, iters: int = 30
) -> tuple[float, float, bool]:
    """Minimise fᵀGf − 2fᵀb over (τ, μ) (= ∫(φᵀf − σ1)² up to a constant) by damped Gauss–Newton."""

    def cost(p: tuple[float, float]) -> float:
        f = _pade_f(*p)
        return float(f @ gram @ f - 2.0 * f @ rhs)

    p = (tau, mu)
    j = cost(p)
    for _ in range(iters):
        jac = _pade_jac(*p)
        grad = jac.T @ (gram @ _pade_f(*p) - rhs)
        hess = jac.T @ gram @ jac
        try:
            step = -np.linalg.solve(hess, grad)
        except np.linalg.LinAlgError:
            return p[0], p[1], False
        for _halving in range(30):
            q = (p[0] + float(step[0]), p[1] + float(step[1]))
            jq = cost(q)
            if jq <= j:
                break
            step = 0.5 * step
        else:
            return p[0], p[1], True
        small = abs(q[0] - p[0]) + abs(q[1] - p[1]) <= 1e-12 * (1.0 + abs(q[0]) + abs(q[1]))
        p, j = q, jq
        if small:
            break
    return p[0], p[1], bool(np.isfinite(p).all())


def scaled_solve(gram: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, float]:
    """Solve G x = b with diagonal (column) scaling; return (x, condition number of scaled G)."""
    d = np.sqrt(np.diag(gram))
    if not np.all(d > 0.0):
        return np.full(len(rhs), np.nan), math.inf
    gs = gram / np.outer(d, d)
    ev = np.linalg.eigvalsh(gs)
    cond = math.inf if ev[0] <= 0.0 else float(ev[-1] / ev[0])
    try:
        xs = np.linalg.solve(gs, rhs / d)
    except np.linalg.LinAlgError:
        return np.full(len(rhs), np.nan), math.inf
    return xs / d, cond


class PadeDelayEstimator:
    """Corrected estimator 1 (MATH.md §3): 4-parameter LS plus Gram-weighted Gauss–Newton."""

    starts_from_history: ClassVar[bool] = False  # needs rest at its start (common zero θm(0))

    def __init__(self, ts: float, cond_max: float, onset_threshold_rad: float) -> None:
        """ts [s]; cond_max: bound on the scaled-Gram condition number; onset gate [rad]."""
        self.ts = ts
        self.cond_max = cond_max
        self.onset_threshold_rad = onset_threshold_rad
        self._chains = [Chain(ts) for _ in range(5)]
        self.fit_durations_s: list[float] = []
        self.reset()

    def reset(self, mu0: float | None = None) -> None:
        """Restart at the next sample (t = 0, new common zero θm(0)); fit durations cleared.
        ``mu0`` is ignored: the linear fit needs no prior μ."""
        for c in self._chains:
            c.reset()
        self._k = 0
        self._c0 = 0.0
        self._g = [0.0] * 10  # upper triangle of ∫φφᵀ, row-major
        self._b = [0.0] * 4
        self.fit_durations_s.clear()
        self.excited = False
        self.last = INVALID

    def start_from_history(
        self, ref: Sequence[float], meas: Sequence[float], score_from: int,
        max_rel_residual: float | None = None, reference: tuple[float, float] | None = None,
        min_contrast: float = 0.0,
    ) -> None:
        """Not possible: σ1 contains the initial conditions, so the estimator needs rest at its
        start (``starts_from_history`` is False)."""
        raise NotImplementedError("the Padé delay estimator needs rest at its start")

    def update(self, theta_ref_rad: float, theta_m_rad: float) -> None:
        """Accumulate one sample (θm* [rad], θm [rad]) into the chains and the Gram; O(1)."""
        if self._k == 0:
            self._c0 = theta_m_rad
        t = self._k * self.ts
        self._k += 1
        x = theta_m_rad - self._c0
        xs = theta_ref_rad - self._c0
        if abs(x) > self.onset_threshold_rad:
            self.excited = True
        t2 = t * t
        t3 = t2 * t
        ca, cb, cc, cl, cs = self._chains
        p = x + xs
        phi = (
            ca.update(-0.5 * t3 * x, 4.5 * t2 * x, -9.0 * t * x, 3.0 * x),
            cb.update(0.0, -t3 * x, 6.0 * t2 * x, -6.0 * t * x),
            cc.update(0.0, 0.0, -2.0 * t3 * x, 6.0 * t2 * x),
            cl.update(0.0, 0.0, -0.5 * t3 * p, 1.5 * t2 * p),
        )
        sigma = cs.update(0.0, 0.0, 0.0, t3 * (x - xs))
        g = self._g
        n = 0
        for i in range(4):
            pi = phi[i]
            self._b[i] += pi * sigma
            for j in range(i, 4):
                g[n] += pi * phi[j]
                n += 1

    def _gram(self) -> np.ndarray:
        gram = np.zeros((4, 4))
        gram[np.triu_indices(4)] = self._g
        return gram + np.triu(gram, 1).T

    def fit(self) -> DelayEstimate:
        """Solve the 4-parameter LS and recover (τ, μ); O(1)."""
        start = time.perf_counter()
        est = self._fit()
        self.fit_durations_s.append(time.perf_counter() - start)
        self.last = est
        return est

    def fit_job(self) -> Callable[[], FitOutcome]:
        """The fit is O(1): run it now (:meth:`fit`) and return a job that returns its outcome
        (no residual, no warm start), for callers that take every estimator's fits as jobs."""
        est = self.fit()
        return ready_job(FitOutcome(est, None, math.nan, self.fit_durations_s[-1]))

    def apply(self, outcome: FitOutcome) -> DelayEstimate:
        """The estimate of a :meth:`fit_job` outcome (the fit installed itself when it ran)."""
        return outcome.estimate

    def _fit(self) -> DelayEstimate:
        if not self.excited:
            return INVALID
        gram = self._gram()
        rhs = np.array(self._b)
        theta, cond = scaled_solve(gram, rhs)
        if not np.isfinite(theta).all():
            return INVALID
        tau, mu, ok = gauss_newton_tau_mu(gram, rhs, float(theta[3]), float(theta[2]))
        valid = ok and cond < self.cond_max and tau > 0.0 and mu > 0.0
        return DelayEstimate(tau, mu, valid)
