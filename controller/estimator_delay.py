"""Delay estimators: θm/θm* = M_μ(s)·e^(−τs), M_μ = 1/(1+μs)² (MATH.md §1, §3; paper eqs. 5–12).

Two estimators share one contract: ``update(theta_ref_rad, theta_m_rad)`` stores or accumulates one
sample in O(1) (θm* the motor command, θm the encoder, both in rad), ``fit() -> DelayEstimate``
(τ [s], μ [s], valid) is run by the caller every ``fit_every_ticks``. Neither estimates anything
before the motor has moved (|θm − θm(0)| > ``onset_threshold_rad``): τ is unknowable before onset.

* :class:`PadeDelayEstimator` — estimator 1 in its corrected, identifiable 4-parameter form
  τμ²·α1 + μ(μ+τ)·β1 + μ·γ1 + τ·λ1 = σ1 (MATH.md §3), linear LS with column scaling, then the
  structured Gram-weighted Gauss–Newton for (τ, μ) started from (θ̂4, θ̂3). θm(0) is subtracted from
  both θm and θm* (σ1 contains P0, so they must share their zero). Exact only on a Padé plant.
* :class:`ExactDelayEstimator` — the recommended output-error fit with the exact dead time:
  min Σ(θm − M_μ e^(−τs) θm*)² over all samples since the start, θm* interpolated linearly (FOH),
  grid search over τ ∈ [0, τ_max) at μ = μ0 first, then bounded LM warm-started; fits with relative
  residual > ``max_rel_residual`` are rejected and re-gridded; the residual energy expected from the
  encoder (``noise_std_rad``² per sample since the first moving one, e.g. LSB²/12) is discounted
  first, else quantisation alone rejects the fits at onset. With a ZOH actuator the fitted delay
  contains Ts/2, which is subtracted. Assumes rest for more than τ before the start, or
  (:meth:`ExactDelayEstimator.start_from_history`, MATH.md §9.5) starts from a stored history of
  samples: those before ``score_from`` are input history only, the fit scores the later ones with
  a free offset and a free initial response of M_μ (its two modes, which decay within ~5μ), so it
  needs no rest and ignores whatever the motor did before (a held set point, a drive fault); its
  relative residual is taken against the part of θm those do not explain. O(N) per fit; the
  fit durations (time.perf_counter, cost reporting only) are kept in ``fit_durations_s``.
  A fit can run outside the owner's thread: :meth:`ExactDelayEstimator.fit_job` snapshots the
  samples and warm start into a closure returning a :class:`FitOutcome`, which
  :meth:`ExactDelayEstimator.apply` installs (``fit`` = both at once).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np
from scipy.signal import lfilter

from controller.operators import Chain

MU_BOUNDS_S = (0.002, 0.2)


@dataclass(frozen=True, slots=True)
class DelayEstimate:
    """tau: dead time [s]; mu: motor double-pole time constant [s]; valid gate."""

    tau: float
    mu: float
    valid: bool


INVALID = DelayEstimate(math.nan, math.nan, False)


class DelayEstimator(Protocol):
    """Common contract of both delay estimators."""

    last: DelayEstimate
    excited: bool
    fit_durations_s: list[float]

    def update(self, theta_ref_rad: float, theta_m_rad: float) -> None: ...

    def fit(self) -> DelayEstimate: ...

    def reset(self) -> None: ...


# --------------------------------------------------------------------------------------------
# Estimator 1, corrected Padé form
# --------------------------------------------------------------------------------------------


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

    def __init__(self, ts: float, cond_max: float, onset_threshold_rad: float) -> None:
        """ts [s]; cond_max: bound on the scaled-Gram condition number; onset gate [rad]."""
        self.ts = ts
        self.cond_max = cond_max
        self.onset_threshold_rad = onset_threshold_rad
        self._chains = [Chain(ts) for _ in range(5)]
        self.fit_durations_s: list[float] = []
        self.reset()

    def reset(self) -> None:
        """Restart at the next sample (t = 0, new common zero θm(0)); fit durations cleared."""
        for c in self._chains:
            c.reset()
        self._k = 0
        self._c0 = 0.0
        self._g = [0.0] * 10  # upper triangle of ∫φφᵀ, row-major
        self._b = [0.0] * 4
        self.fit_durations_s.clear()
        self.excited = False
        self.last = INVALID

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


# --------------------------------------------------------------------------------------------
# Recommended: output-error fit with the exact dead time
# --------------------------------------------------------------------------------------------


LM_MAX_ITERATIONS = 30
LM_STEP_TOL = 1e-3  # stop when a step moves each parameter by < 0.1 % of its difference step


def motor_foh_filter(mu: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact FOH (triangle-hold) discretisation of M(s) = 1/(1+μs)²: (b, a) in powers of z⁻¹."""
    q = math.exp(-ts / mu)
    c = 2.0 * mu / ts
    b = np.array([1.0 - c + q + q * c, c * (1.0 - q * q) - 4.0 * q, q * (q + q * c + 1.0 - c)])
    a = np.array([1.0, -2.0 * q, q * q])
    return b, a


def simulate_delayed_motor(u: np.ndarray, tau: float, mu: float, ts: float) -> np.ndarray:
    """Response of M_μ e^(−τs) from rest to the FOH-interpolated samples u (u = 0 before t = 0)."""
    n = len(u)
    k = np.arange(n, dtype=float)
    ud = np.interp(k - tau / ts, k, u, left=0.0)
    b, a = motor_foh_filter(mu, ts)
    return lfilter(b, a, ud)


def grid_delay(u: np.ndarray, y: np.ndarray, mu: float, ts: float, tau_max: float) -> float:
    """Best integer-sample delay τ = d·Ts < tau_max at fixed μ (least squares over shifts)."""
    n = len(y)
    y0 = lfilter(*motor_foh_filter(mu, ts), u)
    shifts = max(1, min(n, math.ceil(tau_max / ts - 1e-9)))
    cross = np.correlate(y, y0, mode="full")[n - 1 : n - 1 + shifts]
    energy = np.cumsum(y0 * y0)[::-1][:shifts]
    sse = float(y @ y) - 2.0 * cross + energy
    return float(np.argmin(sse)) * ts


@lru_cache(maxsize=8)  # an LM step evaluates several τ at the same μ
def free_response_basis(n: int, mu: float, ts: float) -> np.ndarray:
    """Orthonormal basis (n × 3) of an offset and the free response of M_μ (e^(−t/μ),
    (t/μ)·e^(−t/μ), t = k·Ts): what a fit from stored samples leaves free at its first scored
    sample, so that the motor state there (whatever the input was before) does not matter.
    Read only (cached)."""
    x = np.arange(n) * (ts / mu)
    decay = np.exp(-x)
    q, _r = np.linalg.qr(np.column_stack((np.ones(n), decay, x * decay)))
    q.setflags(write=False)
    return q


def _project(q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x minus its part in the span of the orthonormal columns of q."""
    return x - q @ (q.T @ x)


def grid_delay_scored(
    u: np.ndarray, y: np.ndarray, score_from: int, mu: float, ts: float, tau_max: float
) -> float:
    """As :func:`grid_delay`, scoring only y[score_from:] with the offset and free response of
    :func:`free_response_basis` projected out; u is taken at rest (u = 0) before its first
    sample."""
    n = len(y)
    shifts = max(1, math.ceil(tau_max / ts - 1e-9))
    y0 = np.concatenate((np.zeros(shifts), lfilter(*motor_foh_filter(mu, ts), u)))
    s = score_from + shifts  # index of the first scored sample in y0
    ys = y[score_from:]
    m = len(ys)
    q = free_response_basis(m, mu, ts)
    window = y0[s - shifts + 1 : n + shifts]

    def cross(v: np.ndarray) -> np.ndarray:
        """Σ_j v[j]·y0[s + j − d] for d = 0 … shifts−1."""
        return np.correlate(window, v, mode="valid")[::-1]

    c2 = np.concatenate(([0.0], np.cumsum(y0 * y0)))
    lo = s - np.arange(shifts)
    energy = c2[lo + m] - c2[lo]
    sse = float(ys @ ys) - 2.0 * cross(ys) + energy
    qy = q.T @ ys
    for i in range(q.shape[1]):  # minus the part of (model − y) in the basis
        sse -= (cross(q[:, i]) - qy[i]) ** 2
    return float(np.argmin(sse)) * ts


@dataclass(frozen=True, slots=True)
class FitOutcome:
    """One exact-delay fit: the estimate, the warm start for the next fit (None: re-grid), the
    relative residual, the fit duration [s] and the relative residual of the reference model
    (nan without one)."""

    estimate: DelayEstimate
    warm: tuple[float, float] | None
    rel_residual: float
    duration_s: float
    reference_rel: float = math.nan
    excited: bool = True


NOT_EXCITED = FitOutcome(INVALID, None, math.nan, 0.0, excited=False)


def _not_excited() -> FitOutcome:
    return NOT_EXCITED


@dataclass(frozen=True, slots=True)
class _OeProblem:
    """Everything one fit needs, copied out of the estimator (a fit job owns it alone)."""

    u: np.ndarray  # θm* − θm*(0) [rad]
    y: np.ndarray  # θm [rad] (− θm(0) at rest)
    score_from: int  # first scored sample; 0 at rest (then nothing is projected out)
    warm: tuple[float, float] | None
    mu0: float
    ts: float
    tau_max: float
    max_rel_residual: float
    allowance: float  # residual energy expected from the encoder [rad²]
    zoh: bool
    reference: tuple[float, float] | None  # (τ, μ) [s] whose residual is reported too

    def scored(self, p: np.ndarray) -> np.ndarray:
        """Scored model response of (τ, μ) = p."""
        return simulate_delayed_motor(self.u, p[0], p[1], self.ts)[self.score_from :]

    def residual(self, p: np.ndarray) -> np.ndarray:
        """Scored residual of (τ, μ) = p; from stored samples, with the offset and the free
        response of M_μ projected out (:func:`free_response_basis`)."""
        r = self.scored(p) - self.y[self.score_from :]
        if not self.score_from:
            return r
        return _project(free_response_basis(len(r), float(p[1]), self.ts), r)

    def signal_norm(self, mu: float) -> float:
        """Norm of what the delay model has to explain: θm at rest; from stored samples, the
        part of θm beyond the offset, the free response of M_μ and the encoder allowance (so a
        model that explains nothing has a relative residual ≥ 1)."""
        ys = self.y[self.score_from :]
        if not self.score_from:
            return math.sqrt(float(ys @ ys))
        py = _project(free_response_basis(len(ys), mu, self.ts), ys)
        return math.sqrt(max(float(py @ py) - self.allowance, 0.0))

    def solve(self) -> FitOutcome:
        """Warm-started bounded LM, re-gridded when the residual gate fails (MATH.md §3)."""
        start = time.perf_counter()
        p, rel = (None, math.inf)
        if self.warm is not None:
            p, rel = self.refine(self.warm)
        if rel > self.max_rel_residual:
            if self.score_from:
                d = grid_delay_scored(self.u, self.y, self.score_from, self.mu0, self.ts,
                                      self.tau_max)
            else:
                d = grid_delay(self.u, self.y, self.mu0, self.ts, self.tau_max)
            p, rel = self.refine((d, self.mu0))
        if rel > self.max_rel_residual:
            est, warm = DelayEstimate(math.nan, math.nan, False), None
        else:
            tau = p[0] - 0.5 * self.ts if self.zoh else p[0]
            est, warm = DelayEstimate(tau, p[1], True), p
        ref_rel = math.nan
        if self.reference is not None:
            tau_ref = self.reference[0] + (0.5 * self.ts if self.zoh else 0.0)
            r = self.residual(np.array([tau_ref, self.reference[1]]))
            ref_rel = self._relative(float(r @ r), self.reference[1])
        return FitOutcome(est, warm, rel, time.perf_counter() - start, ref_rel)

    def _relative(self, cost: float, mu: float) -> float:
        """Relative residual of a residual energy at μ [s], net of the encoder allowance."""
        excess = max(cost - self.allowance, 0.0)
        ynorm = self.signal_norm(mu)
        return math.sqrt(excess) / ynorm if ynorm > 0.0 else math.inf

    def refine(self, p0: tuple[float, float]) -> tuple[tuple[float, float], float]:
        """Bounded Levenberg–Marquardt from p0; return ((τ, μ), relative residual net of the
        allowance). Two parameters: central-difference Jacobian, 2×2 normal equations."""
        lo = (0.0, MU_BOUNDS_S[0])
        hi = (self.tau_max, MU_BOUNDS_S[1])
        p = np.clip(np.asarray(p0, dtype=float), lo, hi)
        r = self.residual(p)
        cost = float(r @ r)
        steps = np.array([0.05 * self.ts, 1e-4])
        lam = 1e-3
        for _ in range(LM_MAX_ITERATIONS):
            jac = np.empty((len(r), 2))
            for i in range(2):
                dp = np.zeros(2)
                dp[i] = steps[i]
                hi_p, lo_p = np.clip(p + dp, lo, hi), np.clip(p - dp, lo, hi)
                if self.score_from:  # the projection depends on μ
                    diff = self.residual(hi_p) - self.residual(lo_p)
                else:
                    diff = self.scored(hi_p) - self.scored(lo_p)
                jac[:, i] = diff / (hi_p[i] - lo_p[i])
            a_mat, grad = jac.T @ jac, jac.T @ r
            improved = False
            for _ in range(8):
                damped = a_mat + lam * np.diag(np.diag(a_mat) + 1e-30)
                p_new = np.clip(p - np.linalg.solve(damped, grad), lo, hi)
                r_new = self.residual(p_new)
                cost_new = float(r_new @ r_new)
                if cost_new < cost:
                    improved = True
                    lam = max(lam / 4.0, 1e-9)
                    break
                lam *= 8.0
            if not improved:
                break
            step = np.abs(p_new - p) / steps
            p, r, cost = p_new, r_new, cost_new
            if step.max() < LM_STEP_TOL:
                break
        return (float(p[0]), float(p[1])), self._relative(cost, float(p[1]))


class ExactDelayEstimator:
    """Output-error fit of (τ, μ) with the exact dead time (MATH.md §3, recommended)."""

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
        self.max_rel_residual = self._max_rel_default
        self.fit_durations_s.clear()
        self.excited = False
        self.rel_residual = math.nan
        self.last = INVALID

    def start_from_history(
        self, ref: Sequence[float], meas: Sequence[float], score_from: int,
        max_rel_residual: float | None = None, reference: tuple[float, float] | None = None,
    ) -> None:
        """Restart (as :meth:`reset`, μ0 kept) from stored samples (θm* [rad], θm [rad]) instead
        of rest (MATH.md §9.5): samples before ``score_from`` (which may lie beyond the history,
        in samples still to come) are input history only; later ones are scored, with a free
        offset and initial motor response. Give at least τ_max of history before
        ``score_from`` (plus ~5μ, the memory of M_μ).
        ``max_rel_residual`` replaces the residual gate until the next reset; the fits also report
        the relative residual of ``reference`` = (τ, μ) [s] (e.g. the model in use)."""
        if len(ref) != len(meas) or len(ref) == 0 or score_from < 1:
            raise ValueError("start_from_history: equal, non-empty histories and score_from >= 1")
        self.reset()
        self._score_from = score_from
        self._reference = reference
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
            return _not_excited
        u = np.array(self._ref) - self._ref[0]
        y = np.array(self._meas)
        s = self._score_from
        if s:
            moving = len(y) - s
        else:
            y = y - y[0]
            moving = len(y) - (self._first_moving or 0)
        problem = _OeProblem(u, y, s, self._p, self.mu0, self.ts, self.tau_max,
                             self.max_rel_residual, self.noise_var * moving,
                             self.input_hold == "zoh", self._reference)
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
