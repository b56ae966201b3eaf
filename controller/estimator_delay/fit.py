"""Output-error fit of θm/θm* = M_μ(s)·e^(−τs), M_μ = 1/(1+μs)², exact dead time (MATH.md §3).

min Σ(θm − M_μ e^(−τs) θm*)² over the scored samples, θm* interpolated linearly (FOH, exact
discretisation of M_μ): grid search over τ ∈ [0, τ_max) at μ = μ0 first, then bounded
Levenberg–Marquardt, warm-started from the previous fit. A fit whose relative residual exceeds
``max_rel_residual`` is rejected and re-gridded; the residual energy expected from the encoder
(noise² per sample since the first moving one, e.g. LSB²/12) is discounted first, else quantisation
alone rejects the fits at onset. With a ZOH actuator the fitted delay contains Ts/2, which is
subtracted. From stored samples (MATH.md §9.5) the scored part gets a free offset and a free
initial response of M_μ (its two modes, which decay within ~5μ), projected out, and the relative
residual is taken against the part of θm those do not explain. Also the results every delay
estimator returns (:class:`DelayEstimate`, :class:`FitOutcome`).
Units: angles [rad], τ, μ, Ts and durations [s].
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from functools import lru_cache, partial
from typing import Any

import numpy as np

from controller.dsp import lfilter

try:  # numpy's private LAPACK gufuncs, behind np.linalg.qr
    from numpy.linalg import _umath_linalg

    _QR: tuple[Any, Any] | None = (_umath_linalg.qr_r_raw, _umath_linalg.qr_reduced)
except (ImportError, AttributeError):
    _QR = None

MU_BOUNDS_S = (0.002, 0.2)
LM_MAX_ITERATIONS = 30
LM_STEP_TOL = 1e-3  # stop when a step moves each parameter by < 0.1 % of its difference step
SEPARATION_S = 0.05
"""Two residual minima closer than this [s] are one delay (a few μ: M_μ's own smearing)."""


@dataclass(frozen=True, slots=True)
class DelayEstimate:
    """tau: dead time [s]; mu: motor double-pole time constant [s]; valid gate."""

    tau: float
    mu: float
    valid: bool

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return _by_fields(self)


def _by_fields(result: Any) -> tuple[Any, tuple[Any, ...]]:
    """Pickled as a call with its fields: a fit's job and results cross to and from the fit
    process (controller.fitting), and a compiled frozen dataclass has no default reduction."""
    return type(result), tuple(getattr(result, f.name) for f in fields(result))


INVALID = DelayEstimate(math.nan, math.nan, False)


@dataclass(frozen=True, slots=True)
class FitOutcome:
    """One delay fit: the estimate, the warm start for the next fit (None: re-grid), the
    relative residual (nan: none), the fit duration [s] and the relative residual of the
    reference model (nan without one); ``excited`` False: no fit ran (before motor onset);
    ``contrast``: that of :func:`delay_contrast` (inf: not taken)."""

    estimate: DelayEstimate
    warm: tuple[float, float] | None
    rel_residual: float
    duration_s: float
    reference_rel: float = math.nan
    excited: bool = True
    contrast: float = math.inf  # of a fit from stored samples with a contrast gate

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return _by_fields(self)


NOT_EXCITED = FitOutcome(INVALID, None, math.nan, 0.0, excited=False)


def _identity(outcome: FitOutcome) -> FitOutcome:
    return outcome


def ready_job(outcome: FitOutcome) -> Callable[[], FitOutcome]:
    """A (picklable) fit job whose outcome is already known."""
    return partial(_identity, outcome)


def motor_foh_filter(mu: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact FOH (triangle-hold) discretisation of M(s) = 1/(1+μs)²: (b, a) in powers of z⁻¹."""
    q = math.exp(-ts / mu)
    c = 2.0 * mu / ts
    b = np.array([1.0 - c + q + q * c, c * (1.0 - q * q) - 4.0 * q, q * (q + q * c + 1.0 - c)])
    a = np.array([1.0, -2.0 * q, q * q])
    return b, a


@lru_cache(maxsize=4)  # a fit simulates ~20 times at the same length
def _sample_index(n: int) -> np.ndarray:
    """0, 1, …, n − 1 as floats (read only: cached)."""
    k = np.arange(n, dtype=float)
    k.setflags(write=False)
    return k


def simulate_delayed_motor(u: np.ndarray, tau: float, mu: float, ts: float) -> np.ndarray:
    """Response of M_μ e^(−τs) from rest to the FOH-interpolated samples u (u = 0 before t = 0)."""
    k = _sample_index(len(u))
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
    a = np.empty((n, 3))
    a[:, 0], a[:, 1], a[:, 2] = 1.0, decay, x * decay
    q = orthonormal_columns(a)
    q.setflags(write=False)
    return q


def orthonormal_columns(a: np.ndarray) -> np.ndarray:
    """np.linalg.qr(a)[0] of a float64 matrix with more rows than columns, bit for bit: the same
    LAPACK factorisation through numpy's own gufuncs, without the wrapper's checks, its copy of
    ``a`` (overwritten here) and its R (3/4 of a fit's QR time went there). numpy's qr where
    those gufuncs are not found."""
    if _QR is None:
        return np.linalg.qr(a)[0]
    raw, reduced = _QR
    tau = raw(a, signature="d->d")
    return reduced(a, tau, signature="dd->d")


def _project(q: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x minus its part in the span of the orthonormal columns of q."""
    return x - q @ (q.T @ x)


def grid_profile_scored(
    u: np.ndarray, y: np.ndarray, score_from: int, mu: float, ts: float, tau_max: float
) -> np.ndarray:
    """Residual energy [rad²] of every integer-sample delay d·Ts < tau_max at fixed μ, scoring
    only y[score_from:] with the offset and free response of :func:`free_response_basis`
    projected out; u is taken at rest (u = 0) before its first sample."""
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
    return sse


def grid_delay_scored(
    u: np.ndarray, y: np.ndarray, score_from: int, mu: float, ts: float, tau_max: float
) -> float:
    """Best integer-sample delay [s] of :func:`grid_profile_scored`."""
    return float(np.argmin(grid_profile_scored(u, y, score_from, mu, ts, tau_max))) * ts


def delay_contrast(sse: np.ndarray, ts: float, allowance: float) -> tuple[float, float]:
    """(best delay [s], contrast) of a residual profile over d·Ts: the contrast is the residual
    (net of the encoder ``allowance`` [rad²]) of the best local minimum more than
    SEPARATION_S from the best one over the best one's (inf when there is none). Near 1, two
    delays explain θm alike: a near-periodic motion (the ringing of a mistuned loop at rest)
    fits every delay that shifts it by a whole period."""
    best = int(np.argmin(sse))
    inner = sse[1:-1]
    minima = np.nonzero((inner < sse[:-2]) & (inner <= sse[2:]))[0] + 1
    far = minima[np.abs(minima - best) * ts > SEPARATION_S]
    if far.size == 0:
        return best * ts, math.inf
    floor = math.sqrt(max(float(sse[best]) - allowance, 0.0))
    second = math.sqrt(max(float(np.min(sse[far])) - allowance, 0.0))
    return best * ts, second / floor if floor > 0.0 else math.inf


@dataclass(frozen=True, slots=True)
class DelayCheck:
    """A check of the delay in use on stored samples (:meth:`OeProblem.check`): the grid's best
    delay ``tau_s`` [s], the relative residuals there and at the delay in use, and the contrast
    of :func:`delay_contrast`."""

    tau_s: float
    rel: float
    reference_rel: float
    contrast: float

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return _by_fields(self)


@dataclass(frozen=True, slots=True)
class OeProblem:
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
    min_contrast: float = 0.0  # from stored samples: a fit below this contrast is ambiguous

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return _by_fields(self)

    def scored(self, p: Sequence[float]) -> np.ndarray:
        """Scored model response of (τ, μ) = p."""
        return simulate_delayed_motor(self.u, p[0], p[1], self.ts)[self.score_from :]

    def residual(self, p: Sequence[float]) -> np.ndarray:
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
        """Warm-started bounded LM, re-gridded when the residual gate fails (MATH.md §3). From
        stored samples with ``min_contrast``: the residual profile over the delay grid is always
        taken, the fit starts from its best delay too when the warm start lies in another
        minimum, and a fit whose contrast (:func:`delay_contrast`) is below ``min_contrast`` is
        invalid: at rest the motion may fit several delays alike."""
        start = time.perf_counter()
        p: tuple[float, float] = (math.nan, math.nan)
        rel = contrast = math.inf
        if self.warm is not None:
            p, rel = self.refine(self.warm)
        if self.score_from and self.min_contrast > 0.0:
            d, contrast = delay_contrast(self._profile(), self.ts, self.allowance)
            if not abs(p[0] - d) <= SEPARATION_S:
                p_grid, rel_grid = self.refine((d, self.mu0))
                if not rel <= rel_grid:
                    p, rel = p_grid, rel_grid
        elif rel > self.max_rel_residual:
            if self.score_from:
                d = float(np.argmin(self._profile())) * self.ts
            else:
                d = grid_delay(self.u, self.y, self.mu0, self.ts, self.tau_max)
            p, rel = self.refine((d, self.mu0))
        if rel > self.max_rel_residual or contrast < self.min_contrast:
            est, warm = DelayEstimate(math.nan, math.nan, False), None
        else:
            tau = p[0] - 0.5 * self.ts if self.zoh else p[0]
            est, warm = DelayEstimate(tau, p[1], True), p
        ref_rel = math.nan
        if self.reference is not None:
            tau_ref = self.reference[0] + (0.5 * self.ts if self.zoh else 0.0)
            r = self.residual((tau_ref, self.reference[1]))
            ref_rel = self._relative(float(r @ r), self.reference[1])
        return FitOutcome(est, warm, rel, time.perf_counter() - start, ref_rel,
                          contrast=contrast)

    def check(self, tau_ref: float) -> DelayCheck:
        """Compare the best delay of the grid at μ0 (from stored samples) with ``tau_ref`` [s],
        the delay in use: a grid alone, no refinement (about 1 ms), since it only has to say
        whether the model in use still fits."""
        sse = self._profile()
        best, contrast = delay_contrast(sse, self.ts, self.allowance)
        at_ref = float(sse[min(max(round(tau_ref / self.ts), 0), len(sse) - 1)])
        return DelayCheck(best, self._relative(float(np.min(sse)), self.mu0),
                          self._relative(at_ref, self.mu0), contrast)

    def _profile(self) -> np.ndarray:
        """Residual energy over the delay grid at μ0 (from stored samples)."""
        return grid_profile_scored(self.u, self.y, self.score_from, self.mu0, self.ts,
                                   self.tau_max)

    def _relative(self, cost: float, mu: float) -> float:
        """Relative residual of a residual energy at μ [s], net of the encoder allowance."""
        excess = max(cost - self.allowance, 0.0)
        ynorm = self.signal_norm(mu)
        return math.sqrt(excess) / ynorm if ynorm > 0.0 else math.inf

    def refine(self, p0: tuple[float, float]) -> tuple[tuple[float, float], float]:
        """Bounded Levenberg–Marquardt from p0; return ((τ, μ), relative residual net of the
        allowance). Two parameters: central-difference Jacobian, 2×2 normal equations. The two
        parameters are floats (numpy's arithmetic on them, clipped as np.clip does)."""
        bounds = ((0.0, self.tau_max), MU_BOUNDS_S)
        p = (_clip(float(p0[0]), *bounds[0]), _clip(float(p0[1]), *bounds[1]))
        r = self.residual(p)
        cost = float(r @ r)
        steps = (0.05 * self.ts, 1e-4)
        lam = 1e-3
        for _ in range(LM_MAX_ITERATIONS):
            jac = self._jacobian(p, steps, bounds, len(r))
            a_mat, grad = jac.T @ jac, jac.T @ r
            (a00, a01), (a10, a11) = a_mat.tolist()
            improved = False
            for _ in range(8):  # a_mat + lam·diag(diag(a_mat) + 1e-30), term by term
                damped = np.array([[a00 + lam * (a00 + 1e-30), a01 + lam * 0.0],
                                   [a10 + lam * 0.0, a11 + lam * (a11 + 1e-30)]])
                d0, d1 = np.linalg.solve(damped, grad).tolist()
                p_new = (_clip(p[0] - d0, *bounds[0]), _clip(p[1] - d1, *bounds[1]))
                r_new = self.residual(p_new)
                cost_new = float(r_new @ r_new)
                if cost_new < cost:
                    improved = True
                    lam = max(lam / 4.0, 1e-9)
                    break
                lam *= 8.0
            if not improved:
                break
            small = (abs(p_new[0] - p[0]) / steps[0] < LM_STEP_TOL
                     and abs(p_new[1] - p[1]) / steps[1] < LM_STEP_TOL)
            p, r, cost = p_new, r_new, cost_new
            if small:
                break
        return p, self._relative(cost, p[1])

    def _jacobian(self, p: tuple[float, float], steps: tuple[float, float],
                  bounds: tuple[tuple[float, float], ...], n: int) -> np.ndarray:
        """Central-difference Jacobian (n × 2) of the residual at p, the steps clipped to the
        bounds."""
        jac = np.empty((n, 2))
        for i in range(2):
            hi_p, lo_p = list(p), list(p)
            for j in range(2):  # p ± steps[i] along i, p ± 0.0 along the other (as numpy's)
                step = steps[i] if j == i else 0.0
                hi_p[j] = _clip(p[j] + step, *bounds[j])
                lo_p[j] = _clip(p[j] - step, *bounds[j])
            if self.score_from:  # the projection depends on μ
                diff = self.residual(hi_p) - self.residual(lo_p)
            else:
                diff = self.scored(hi_p) - self.scored(lo_p)
            jac[:, i] = diff / (hi_p[i] - lo_p[i])
        return jac


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float: max with lo, then min with hi, nan kept (so −0.0 at lo = 0.0 gives
    0.0, as numpy's)."""
    if not x > lo and x == x:
        x = lo
    if not x < hi and x == x:
        x = hi
    return x
