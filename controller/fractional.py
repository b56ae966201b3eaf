"""Band-limited fractional derivative D^α = s·s^(α−1) (MATH.md §6, paper eq. 29; §7 notes ii–iii).

Continuous design:  D(s) = s/(1 + s/p) · O(s),  O(s) ≈ s^(α−1) the Oustaloup approximation on
[band_low, band_high] rad/s with 2N+1 real zero/pole pairs (N = ``order``),

    O(s) = wh^γ ∏_{k=−N..N} (s + ω'_k)/(s + ω_k),   γ = α − 1,
    ω'_k = wb (wh/wb)^((k + N + (1−γ)/2)/(2N+1)),   ω_k = wb (wh/wb)^((k + N + (1+γ)/2)/(2N+1)).

Each factor is discretised by Tustin at Ts. The derivative stage is realised as its own first-order
difference y = g·(x − x_prev) − a·y_prev, so D(1) = 0 exactly (no proportional part, MATH.md §7),
followed by O(z) as second-order sections in transposed direct form II (MATH.md §9.10: no
high-order state space). Units: the output is (input unit)·s^(−α); for an input in rad it is
rad·s^(−α). The per-sample path uses plain Python floats only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import dsp


def resolve_ts(ts_s: float | None) -> float:
    """Ts [s]: ts_s if given, else the rig tick (SYNC cycle time of protocol/flexhil.dbc)."""
    if ts_s is not None:
        return float(ts_s)
    from protocol.timing import TS_S  # lazy: loads the DBC

    return TS_S


@dataclass(frozen=True, slots=True)
class FractionalSettings:
    """Band limits of D^α: Oustaloup band [rad/s], order N, derivative pole p [rad/s]."""

    band_low_rad_s: float
    band_high_rad_s: float
    order: int
    derivative_pole_rad_s: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> FractionalSettings:
        """Read the [fractional] section of the parsed hil.toml."""
        f = cfg["fractional"]
        return cls(
            band_low_rad_s=float(f["band_low_rad_s"]),
            band_high_rad_s=float(f["band_high_rad_s"]),
            order=int(f["order"]),
            derivative_pole_rad_s=float(f["derivative_pole_rad_s"]),
        )


def oustaloup_zpk(
    gamma: float, band_low_rad_s: float, band_high_rad_s: float, order: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """Continuous Oustaloup s^γ on [wb, wh]: (zeros, poles, gain) with 2N+1 real pairs [rad/s]."""
    wb, wh, n = band_low_rad_s, band_high_rad_s, order
    k = np.arange(-n, n + 1, dtype=float)
    ratio = wh / wb
    zero_freqs = wb * ratio ** ((k + n + 0.5 * (1.0 - gamma)) / (2 * n + 1))
    pole_freqs = wb * ratio ** ((k + n + 0.5 * (1.0 + gamma)) / (2 * n + 1))
    return -zero_freqs, -pole_freqs, wh**gamma


def _tustin_real(root: float, c: float) -> float:
    """Tustin image of a real s-plane root; c = 2/Ts."""
    return (c + root) / (c - root)


def _discrete_oustaloup_sos(
    gamma: float, ts_s: float, band_low: float, band_high: float, order: int
) -> np.ndarray:
    """Tustin-discretised Oustaloup s^γ as an (n, 6) SOS array [b0 b1 b2 1 a1 a2]."""
    zc, pc, kc = oustaloup_zpk(gamma, band_low, band_high, order)
    c = 2.0 / ts_s
    zd = np.array([_tustin_real(z, c) for z in zc])
    pd = np.array([_tustin_real(p, c) for p in pc])
    # each factor (s − z)/(s − p) → (c − z)/(c − p) · (1 − zd z⁻¹)/(1 − pd z⁻¹)
    kd = kc * float(np.prod((c - zc) / (c - pc)))
    return dsp.zpk2sos(zd, pd, kd)


class FractionalDerivative:
    """Discrete band-limited D^α; ``update(x) -> y`` per sample (plain floats, O(order))."""

    __slots__ = (
        "alpha", "ts_s", "band_low_rad_s", "band_high_rad_s", "order", "derivative_pole_rad_s",
        "sos", "_g", "_a", "_x_prev", "_y_prev", "_sections", "_s1", "_s2",
    )

    def __init__(
        self,
        alpha: float,
        ts_s: float,
        band_low_rad_s: float,
        band_high_rad_s: float,
        order: int,
        derivative_pole_rad_s: float,
    ) -> None:
        """alpha ∈ (0, 2); ts_s [s]; Oustaloup band [rad/s], order N; derivative pole p [rad/s]."""
        _check(alpha, ts_s, band_low_rad_s, band_high_rad_s, order, derivative_pole_rad_s)
        self.alpha = float(alpha)
        self.ts_s = float(ts_s)
        self.band_low_rad_s = float(band_low_rad_s)
        self.band_high_rad_s = float(band_high_rad_s)
        self.order = int(order)
        self.derivative_pole_rad_s = float(derivative_pole_rad_s)
        # derivative stage s/(1+s/p), Tustin: y = g(x − x_prev) − a·y_prev
        c = 2.0 / ts_s
        p = derivative_pole_rad_s
        self._g = c * p / (p + c)
        self._a = (p - c) / (p + c)
        self.sos = _discrete_oustaloup_sos(
            alpha - 1.0, ts_s, band_low_rad_s, band_high_rad_s, order
        )
        self._sections = tuple(tuple(float(v) for v in (r[0], r[1], r[2], r[4], r[5]))
                               for r in self.sos)
        self.reset_to(0.0)

    @classmethod
    def from_settings(
        cls, alpha: float, ts_s: float, settings: FractionalSettings
    ) -> FractionalDerivative:
        """Build from α, Ts [s] and a :class:`FractionalSettings`."""
        return cls(
            alpha=alpha,
            ts_s=ts_s,
            band_low_rad_s=settings.band_low_rad_s,
            band_high_rad_s=settings.band_high_rad_s,
            order=settings.order,
            derivative_pole_rad_s=settings.derivative_pole_rad_s,
        )

    @classmethod
    def from_config(
        cls, cfg: dict[str, Any], alpha: float, ts_s: float | None = None
    ) -> FractionalDerivative:
        """Build from the parsed hil.toml [fractional], α and Ts [s] (default: the rig tick)."""
        return cls.from_settings(alpha, resolve_ts(ts_s), FractionalSettings.from_config(cfg))

    @property
    def settings(self) -> FractionalSettings:
        """The band limits this filter was built with."""
        return FractionalSettings(
            self.band_low_rad_s, self.band_high_rad_s, self.order, self.derivative_pole_rad_s
        )

    @property
    def full_sos(self) -> np.ndarray:
        """The whole filter as SOS rows [b0 b1 b2 1 a1 a2]: derivative stage, then O(z)."""
        deriv = np.array([[self._g, -self._g, 0.0, 1.0, self._a, 0.0]])
        return np.vstack([deriv, self.sos])

    @property
    def last_input(self) -> float:
        """The previous input sample (the derivative stage's memory)."""
        return self._x_prev

    def reset_to(self, x0: float) -> None:
        """Memory at rest for a constant input x0 since −∞ (output 0 exactly, no kick)."""
        self._x_prev = float(x0)
        self._y_prev = 0.0
        n = len(self._sections)
        self._s1 = [0.0] * n
        self._s2 = [0.0] * n

    def peek(self, x: float) -> float:
        """The output :meth:`update` would give for the input x now, the memory untouched."""
        d = self._g * (x - self._x_prev) - self._a * self._y_prev
        for section, s1 in zip(self._sections, self._s1, strict=True):
            d = section[0] * d + s1
        return d

    def replay(self, xs: Any) -> None:
        """Memory after the input history ``xs`` (oldest first), from rest at its first sample:
        a filter built mid-run starts as if it had run over that history."""
        self._x_prev, self._y_prev, self._s1, self._s2 = self._memory_after(xs)

    def add_response(self, dxs: Any) -> None:
        """Add to the memory the response to the input history ``dxs`` (oldest first, constant
        at its first value before it): by linearity the memory is then the one the input plus
        ``dxs`` would have left. :meth:`shift_memory` is the constant case."""
        x_prev, y_prev, s1, s2 = self._memory_after(dxs)
        self._x_prev += x_prev
        self._y_prev += y_prev
        self._s1 = [a + b for a, b in zip(self._s1, s1, strict=True)]
        self._s2 = [a + b for a, b in zip(self._s2, s2, strict=True)]

    def _memory_after(self, xs: Any) -> tuple[float, float, list[float], list[float]]:
        """(x_prev, y_prev, s1, s2) after the input history ``xs`` from rest at its first
        sample; the filter's own memory untouched."""
        xs = np.asarray(xs, dtype=float)
        n = len(self._sections)
        if xs.size < 2:
            return float(xs[0]), 0.0, [0.0] * n, [0.0] * n
        # the derivative stage from rest at xs[0], then the sections from rest (as update does)
        d, _ = dsp.lfilter([self._g, -self._g], [1.0, self._a], xs[1:],
                           zi=[-self._g * xs[0]])
        sos = np.array([[b0, b1, b2, 1.0, a1, a2] for b0, b1, b2, a1, a2 in self._sections])
        _, zf = dsp.sosfilt(sos, d, np.zeros((n, 2)))
        return (float(xs[-1]), float(d[-1]), [float(z) for z in zf[:, 0]],
                [float(z) for z in zf[:, 1]])

    def shift_memory(self, dx: float) -> None:
        """Add a jump dx of the input to the memory, so that the jump produces no output kick.

        By linearity this is the rest state for the constant dx added to the current memory; the
        derivative stage's rest state for dx is x_prev += dx with zero downstream states.
        """
        self._x_prev += dx

    def update(self, x: float) -> float:
        """One sample: input x, output D^α x."""
        d = self._g * (x - self._x_prev) - self._a * self._y_prev
        self._x_prev = x
        self._y_prev = d
        s1 = self._s1
        s2 = self._s2
        i = 0
        for b0, b1, b2, a1, a2 in self._sections:
            y = b0 * d + s1[i]
            s1[i] = b1 * d - a1 * y + s2[i]
            s2[i] = b2 * d - a2 * y
            d = y
            i += 1
        return d

    def frequency_response(self, w_rad_s: np.ndarray | float) -> np.ndarray:
        """Complex response of the discretised filter at z = e^(jωTs), ω in rad/s."""
        z = np.exp(1j * np.asarray(w_rad_s, dtype=float) * self.ts_s)
        zi = 1.0 / z
        h = self._g * (1.0 - zi) / (1.0 + self._a * zi)
        for b0, b1, b2, a1, a2 in self._sections:
            h = h * (b0 + b1 * zi + b2 * zi * zi) / (1.0 + a1 * zi + a2 * zi * zi)
        return h


def _check(
    alpha: float, ts_s: float, wb: float, wh: float, order: float, pole: float
) -> None:
    """Raise ValueError naming the offending argument."""
    if not 0.0 < alpha < 2.0:
        raise ValueError(f"fractional: alpha = {alpha}: must be in (0, 2)")
    if not ts_s > 0.0:
        raise ValueError(f"fractional: ts_s = {ts_s}: must be > 0")
    if not 0.0 < wb < wh:
        raise ValueError(
            f"fractional: band_low_rad_s = {wb}, band_high_rad_s = {wh}: need 0 < low < high"
        )
    if int(order) != order or order < 1:
        raise ValueError(f"fractional: order = {order}: must be an integer >= 1")
    if not pole > 0.0 or not math.isfinite(pole):
        raise ValueError(f"fractional: derivative_pole_rad_s = {pole}: must be finite and > 0")
