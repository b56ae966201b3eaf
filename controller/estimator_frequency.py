"""Estimator 2: vibration frequency w and stiffness k (MATH.md §4, paper eqs. 13–21, corrected).

From (s³ + w²s)Γ̂ − k s³θm − χ(s² + w²) − IC = 0 and the operator P_n of MATH.md §2:

    w²·α2 + k·β2 = γ2,   α2 = P1[Γ̂],  β2 = −P3[θm],  γ2 = −P3[Γ̂]

(the printed filter (19) flips the signs of the β2/γ2 inputs below t³; not used here). The
regressors are free of the gauge offset χ and of initial conditions, so the estimator may be
(re)started mid-motion. The first sample of each signal is subtracted (MATH.md §9.3; P_n, n ≥ 1,
annihilates constants, so this only reduces cancellation). The Gram ∫φφᵀ and ∫φγ2 are accumulated
recursively and solved every sample with column scaling; the estimate is valid when the scaled Gram
condition number is below ``cond_max`` and ŵ² > 0.

Inputs: θm [rad], Γ̂ [N·m]. Outputs: ω = ŵ [rad/s], k̂ [N·m/rad]. Plain floats per sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.operators import Chain


@dataclass(frozen=True, slots=True)
class FrequencyEstimate:
    """One estimate: omega [rad/s] (nan if ŵ² ≤ 0), k [N·m/rad], valid gate."""

    omega: float
    k: float
    valid: bool


INVALID = FrequencyEstimate(math.nan, math.nan, False)


def solve_scaled_2x2(
    gaa: float, gab: float, gbb: float, ba: float, bb: float
) -> tuple[float, float, float]:
    """Solve [[gaa, gab], [gab, gbb]] x = [ba, bb] with column scaling; return (x0, x1, cond).

    cond is the 2-norm condition number of the scaled (unit-diagonal) Gram; inf if singular.
    """
    if not (gaa > 0.0 and gbb > 0.0):
        return math.nan, math.nan, math.inf
    da = math.sqrt(gaa)
    db = math.sqrt(gbb)
    r = gab / (da * db)
    ar = abs(r)
    if ar >= 1.0:
        return math.nan, math.nan, math.inf
    cond = (1.0 + ar) / (1.0 - ar)
    det = 1.0 - r * r
    ua = ba / da
    ub = bb / db
    return (ua - r * ub) / (det * da), (ub - r * ua) / (det * db), cond


class FrequencyEstimator:
    """Recursive LS estimator of (w², k); ``update(theta_m, gauge) -> FrequencyEstimate``."""

    __slots__ = (
        "_ts", "cond_max", "_ca", "_cb", "_cg", "_k", "_m0", "_g0",
        "_saa", "_sab", "_sbb", "_sag", "_sbg", "last",
    )

    def __init__(self, ts: float, cond_max: float) -> None:
        """ts: sample period [s]; cond_max: validity bound on the scaled Gram condition number."""
        self._ts = ts
        self.cond_max = cond_max
        self._ca = Chain(ts)
        self._cb = Chain(ts)
        self._cg = Chain(ts)
        self.reset()

    def reset(self) -> None:
        """Restart: zero chains and Gram; the next update is t = 0 and the new first sample."""
        self._ca.reset()
        self._cb.reset()
        self._cg.reset()
        self._k = 0
        self._m0 = 0.0
        self._g0 = 0.0
        self._saa = self._sab = self._sbb = self._sag = self._sbg = 0.0
        self.last = INVALID

    @property
    def elapsed(self) -> float:
        """Local time of the last sample since the (re)start [s]."""
        return max(self._k - 1, 0) * self._ts

    def regressors(self, theta_m_rad: float, gauge_nm: float) -> tuple[float, float, float]:
        """Advance the chains by one sample; return (α2, β2, γ2) without touching the Gram."""
        if self._k == 0:
            self._m0 = theta_m_rad
            self._g0 = gauge_nm
        t = self._k * self._ts
        self._k += 1
        x = theta_m_rad - self._m0
        g = gauge_nm - self._g0
        t2 = t * t
        t3 = t2 * t
        alpha = self._ca.update(0.0, 0.0, -t3 * g, 3.0 * t2 * g)
        beta = self._cb.update(t3 * x, -9.0 * t2 * x, 18.0 * t * x, -6.0 * x)
        gamma = self._cg.update(t3 * g, -9.0 * t2 * g, 18.0 * t * g, -6.0 * g)
        return alpha, beta, gamma

    def update(self, theta_m_rad: float, gauge_nm: float) -> FrequencyEstimate:
        """Feed one sample (θm [rad], Γ̂ [N·m]); return the current estimate."""
        a, b, c = self.regressors(theta_m_rad, gauge_nm)
        self._saa += a * a
        self._sab += a * b
        self._sbb += b * b
        self._sag += a * c
        self._sbg += b * c
        w2, k, cond = solve_scaled_2x2(self._saa, self._sab, self._sbb, self._sag, self._sbg)
        if w2 > 0.0:
            est = FrequencyEstimate(math.sqrt(w2), k, cond < self.cond_max)
        else:
            est = FrequencyEstimate(math.nan, k, False)
        self.last = est
        return est
