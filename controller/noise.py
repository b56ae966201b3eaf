"""Gauge noise in the motor set point (MATH.md §6, §7): its online estimate, and the roll-off of the
filtered predictor's F that keeps its share of θm* within a budget.

All the gauge noise n [N·m] reaches u = θm* through y_meas = θm − Γ̂/k̂, F and Kd·D^α. Where it
matters (far above ωc) the loop is open, so white noise of std σ gives u an rms of σ·G with

    G² = (1/π) ∫_0^π |Kd·D^α(e^(jθ))·F(e^(jθ)) / k̂|² dθ      [rad/(N·m)].

MATH.md's biproper F has the high-frequency gain b2/Tf² = (1 − Re c)/(w*Tf)², which swings with
the phase w*τ* of c (G spans two decades over τ* in 0.3–1 s): a gauge noise the estimators
tolerate can then jitter θm* beyond the drive's following error bound. When σ̂·G exceeds the
budget, F gets the pole p of :mod:`controller.filter_f`, the
highest one that meets it (never below the floor): F(0) = 1 and F(jw*) = e^(jw*τ*) still hold,
and the set-point response (eq. 30) does not depend on F. Within the budget F stays biproper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.filter_f import filter_f_response
from controller.fractional import FractionalDerivative

GRID_POINTS = 256  # midpoints of [0, π] in θ = ωTs for G
BISECTIONS = 12  # halvings of the search interval of ln p (p to 0.15 %)
SECOND_DIFFERENCE_GAIN = 6.0  # E[(n_k − 2n_(k−1) + n_(k−2))²] = 6σ² for white noise


class GaugeNoise:
    """σ̂ [N·m] of the gauge's white noise from its second differences, averaged over
    ``average_s`` (an EWMA corrected for its start at 0): they cancel offsets and ramps, and leave
    (ωTs)² ≈ 1e-3 of the link's torque (ω ≲ 20 rad/s), so they read the noise during moves too.
    nan until ``average_s`` of ticks."""

    __slots__ = ("_a", "_n_min", "_n", "_g1", "_g2", "_ms", "_weight")

    def __init__(self, ts_s: float, average_s: float) -> None:
        self._a = 1.0 - math.exp(-ts_s / average_s)
        self._n_min = max(1, round(average_s / ts_s))
        self._n = 0
        self._g1 = self._g2 = math.nan
        self._ms = 0.0
        self._weight = 0.0  # 1 − (1 − a)^n: the EWMA's weight on the samples so far

    @property
    def std_nm(self) -> float:
        """The estimate σ̂ [N·m] (nan while too few samples)."""
        if self._n < self._n_min:
            return math.nan
        return math.sqrt(self._ms / (self._weight * SECOND_DIFFERENCE_GAIN))

    def update(self, gauge_nm: float) -> None:
        """One tick's gauge reading Γ̂ [N·m]."""
        g1, g2 = self._g1, self._g2
        if g2 == g2:  # two earlier samples: not nan
            d2 = gauge_nm - 2.0 * g1 + g2
            self._ms += self._a * (d2 * d2 - self._ms)
            self._weight += self._a * (1.0 - self._weight)
            self._n += 1
        self._g2, self._g1 = g1, gauge_nm

    def gap(self) -> None:
        """Ticks without a reading: the next differences start afresh."""
        self._g1 = self._g2 = math.nan


@dataclass(frozen=True, slots=True)
class NoiseBudget:
    """hil.toml [smith]: the rms of θm* [rad] the gauge noise may cause, the roll-off floor
    [rad/s] and the averaging time of σ̂ [s]; ``rolloff`` picks F's pole."""

    output_max_rad: float
    rolloff_min_rad_s: float
    average_s: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> NoiseBudget:
        """Read hil.toml [smith]."""
        s = cfg["smith"]
        return cls(float(s["output_noise_max_rad"]), float(s["filter_rolloff_min_rad_s"]),
                   float(s["gauge_noise_average_s"]))

    def rolloff_for(self, noise: GaugeNoise | None, dalpha: FractionalDerivative,
                    p: Any, tau_s: float) -> float:
        """:meth:`rolloff` for the noise estimate so far (None: 0) and the predictor's
        :class:`controller.model.ModelParams` p with τ* = d·Ts [s]."""
        if noise is None:
            return 0.0
        return self.rolloff(noise.std_nm, dalpha, p.kd, p.k_nm_per_rad, p.omega_rad_s, tau_s,
                            p.filter_tf_s, p.filter_order)

    def rolloff(self, sigma_nm: float, dalpha: FractionalDerivative, kd: float, k: float,
                omega_rad_s: float, tau_s: float, tf_s: float, order: int) -> float:
        """F's roll-off pole [rad/s] for σ̂ [N·m] and the model in use (D^α, Kd, k̂ [N·m/rad],
        w* [rad/s], τ* = d·Ts [s], F's Tf [s] and order n): 0 (none) when σ̂·G is within the
        budget or σ̂ unknown."""
        if not (self.output_max_rad > 0.0 and sigma_nm > 0.0):
            return 0.0
        ts = dalpha.ts_s
        theta = (np.arange(GRID_POINTS) + 0.5) * (math.pi / GRID_POINTS)
        d2 = np.abs(kd / k * dalpha.frequency_response(theta / ts)) ** 2
        s = 1j * (omega_rad_s / math.tan(0.5 * omega_rad_s * ts)) * np.tan(0.5 * theta)

        def rms(pole: float) -> float:  # σ̂·G with F's pole p (0: none), F by Tustin at w*
            f = filter_f_response(s, omega_rad_s, tau_s, tf_s, order, pole)
            return sigma_nm * math.sqrt(float(np.mean(d2 * np.abs(f) ** 2)))

        if rms(0.0) <= self.output_max_rad:
            return 0.0
        lo, hi = math.log(self.rolloff_min_rad_s), math.log(10.0 * math.pi / ts)
        if rms(self.rolloff_min_rad_s) > self.output_max_rad:
            return self.rolloff_min_rad_s
        for _ in range(BISECTIONS):  # rms(e^lo) ≤ budget < rms(e^hi)
            mid = 0.5 * (lo + hi)
            if rms(math.exp(mid)) <= self.output_max_rad:
                lo = mid
            else:
                hi = mid
        return math.exp(lo)
