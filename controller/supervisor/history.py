"""Ring of the last samples (θm* [rad], θm [rad]) the supervisor sent and received, kept every
tick so that τ, μ can be re-identified at once from stored samples after an error trigger or in
safe mode (MATH.md §9.5): τ_max plus the transient of M_μ before the first scored sample.
"""

from __future__ import annotations

import math

from controller.identify import IdentifySettings


class InputHistory:
    """The last ``size`` samples (θm*, θm), oldest first on read."""

    __slots__ = ("_size", "_u", "_theta", "_i", "_fill")

    def __init__(self, size: int) -> None:
        """size ≥ 1 samples."""
        if size < 1:
            raise ValueError(f"input history: size must be >= 1, got {size}")
        self._size = size
        self._u = [0.0] * size
        self._theta = [0.0] * size
        self._i = self._fill = 0

    @classmethod
    def for_fits(cls, ident: IdentifySettings, transient_s: float) -> InputHistory:
        """Room for τ_max plus the transient [s] of M_μ before the first scored sample."""
        return cls(math.ceil((ident.tau_max_s + transient_s) / ident.ts_s))

    def __len__(self) -> int:
        return self._fill

    def push(self, u_rad: float, theta_m_rad: float) -> None:
        """Store this tick's set point θm* = u and encoder θm, dropping the oldest when full."""
        i = self._i
        self._u[i] = u_rad
        self._theta[i] = theta_m_rad
        self._i = i + 1 if i + 1 < self._size else 0
        if self._fill < self._size:
            self._fill += 1

    @property
    def last_theta_m(self) -> float:
        """θm of the latest sample [rad] (nan when empty)."""
        return self._theta[self._i - 1] if self._fill else math.nan

    def samples(self) -> tuple[list[float], list[float]]:
        """Copies of the stored (θm*, θm), oldest first."""
        n, i = self._fill, self._i
        if n < self._size:
            return self._u[:n], self._theta[:n]
        return self._u[i:] + self._u[:i], self._theta[i:] + self._theta[:i]
