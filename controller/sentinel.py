"""Convergence sentinel of paper eq. 22 (MATH.md §5): EWMA / EWMSTD of an estimate.

    Z_j = λ1·X_j + (1−λ1)·Z_{j−1},   S_j = sqrt(λ2·(X_j − Z_j)² + (1−λ2)·S²_{j−1}),
    Z_1 = X_1,  S_1 = |X_1|,  converged when S_j/|Z_j| ≤ δ.

Only valid estimates are fed; the first convergence latches the estimate X_j that triggered it
(the last, best-informed value, from which companion parameters such as k̂ or μ̂ are also taken).
S_1 = |X_1| puts a floor on the declaration: a constant X converges at
j = 1 + ceil(2 ln δ / ln(1−λ2)), i.e. 132 fed samples after the first for λ2 = 0.1, δ = 1e-3.
With ``every`` = N the sentinel looks at one call in N (calls are counted whether the estimate is
valid or not, so N is a tick period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SentinelState:
    """converged (latched); value: locked X (None before); z: EWMA; ratio S/|Z|; fed count."""

    converged: bool
    value: float | None
    z: float
    ratio: float
    count: int


def min_samples(lambda2: float, delta: float) -> float:
    """j_min = 2 ln δ / ln(1−λ2): fed samples after the first needed even by a constant input."""
    return 2.0 * math.log(delta) / math.log(1.0 - lambda2)


class Sentinel:
    """EWMA/EWMSTD convergence detector with latch and decimation."""

    __slots__ = ("lambda1", "lambda2", "delta", "every", "_calls", "_z", "_s2", "state")

    def __init__(self, lambda1: float, lambda2: float, delta: float, every: int = 1) -> None:
        """λ1, λ2 in (0, 1]; δ > 0 the relative-spread threshold; every ≥ 1 call decimation."""
        if not (0.0 < lambda1 <= 1.0 and 0.0 < lambda2 < 1.0 and delta > 0.0 and every >= 1):
            raise ValueError(
                f"sentinel needs 0<lambda1<=1, 0<lambda2<1, delta>0, every>=1; got "
                f"{lambda1}, {lambda2}, {delta}, {every}"
            )
        self.lambda1 = lambda1
        self.lambda2 = lambda2
        self.delta = delta
        self.every = every
        self.reset()

    def reset(self) -> None:
        """Forget everything, including a latched lock."""
        self._calls = 0
        self._z = 0.0
        self._s2 = 0.0
        self.state = SentinelState(False, None, math.nan, math.nan, 0)

    @property
    def converged(self) -> bool:
        """True once latched."""
        return self.state.converged

    def update(self, x: float, valid: bool = True) -> SentinelState:
        """Offer one estimate; it is used only if valid, finite and on a decimation tick."""
        st = self.state
        if st.converged:
            return st
        call = self._calls
        self._calls = call + 1
        if call % self.every or not valid or not math.isfinite(x):
            return st
        n = st.count + 1
        if n == 1:
            z = x
            s2 = x * x
        else:
            z = self.lambda1 * x + (1.0 - self.lambda1) * self._z
            e = x - z
            s2 = self.lambda2 * e * e + (1.0 - self.lambda2) * self._s2
        self._z = z
        self._s2 = s2
        ratio = math.sqrt(s2) / abs(z) if z != 0.0 else math.inf
        done = ratio <= self.delta
        self.state = SentinelState(done, x if done else None, z, ratio, n)
        return self.state
