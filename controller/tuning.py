"""Tuning of R(s) = Kd·s^α by paper eq. 32 and design analysis of the loop (MATH.md §6, Fig. 8).

Eq. 32 (MATH.md §6, correct as printed): with L = R·G_θ, G_θ = w²/(s² + w²), and ωc > w,

    α = 2φm/π,   Kd = (ωc² − w²)/(w² ωc^α).

Crossover rules: "scaled" ωc = c·ŵ (MATH.md §6 recommendation, c ≈ 1.7) or "paper" fixed ωc.
Two tunings (:class:`Tunings`): the performance one, and the pre-lock one (docs/prelock.md) in force
while the model is the priors' (a larger φm and F of order 3: robust to their errors), whose set
point follows the performance tuning's response on the model (a reference model, docs/prelock.md).
The analysis evaluates the *discretised* loop L(ω) = Kd·D_d(e^(jωTs))·G_θ(jω) [·M(jω)], with D_d the
filter of :mod:`controller.fractional` and M = 1/(1 + μs)², finds every |L| = 1 crossing, and
computes the damping ζ of the least-damped root of s² + Kd w² s^α + w² = 0 on the principal
Riemann sheet (|arg s| < π). Units: angles in degrees, frequencies in rad/s, times in s. Pure
functions; no I/O (the Nyquist plot is in :mod:`controller.design_plot`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from controller import dsp
from controller.fractional import FractionalDerivative, FractionalSettings, resolve_ts
from protocol.errors import InputError

RULES = ("scaled", "paper")


class TuningError(InputError, ValueError):
    """Eq. 32 cannot give gains for these inputs (e.g. ωc ≤ w: Kd ≤ 0)."""


def gains(
    phase_margin_deg: float, crossover_rad_s: float, omega_rad_s: float
) -> tuple[float, float]:
    """Eq. 32: (α, Kd) for phase margin φm [deg], crossover ωc and link frequency w [rad/s]."""
    if not 0.0 < phase_margin_deg < 180.0:
        raise TuningError(f"tuning: phase_margin_deg = {phase_margin_deg}: must be in (0, 180)")
    if not omega_rad_s > 0.0:
        raise TuningError(f"tuning: omega_rad_s = {omega_rad_s}: must be > 0")
    if not crossover_rad_s > omega_rad_s:
        raise TuningError(
            f"tuning: crossover_rad_s = {crossover_rad_s} must exceed omega_rad_s = {omega_rad_s}"
            " (eq. 32 gives Kd <= 0 otherwise)"
        )
    alpha = 2.0 * math.radians(phase_margin_deg) / math.pi
    w2 = omega_rad_s * omega_rad_s
    kd = (crossover_rad_s**2 - w2) / (w2 * crossover_rad_s**alpha)
    return alpha, kd


@dataclass(frozen=True, slots=True)
class TuningRule:
    """ωc rule and φm of hil.toml [tuning]; ``gains(omega) -> (alpha, kd, crossover)``."""

    rule: str
    phase_margin_deg: float
    crossover_ratio: float
    paper_crossover_rad_s: float

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ValueError(f"tuning: rule = {self.rule!r}: must be one of {RULES}")
        if self.rule == "scaled" and not self.crossover_ratio > 1.0:
            raise ValueError(f"tuning: crossover_ratio = {self.crossover_ratio}: must be > 1")

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> TuningRule:
        """Read the [tuning] section of the parsed hil.toml."""
        t = cfg["tuning"]
        return cls(
            rule=str(t["rule"]),
            phase_margin_deg=float(t["phase_margin_deg"]),
            crossover_ratio=float(t["crossover_ratio"]),
            paper_crossover_rad_s=float(t["paper_crossover_rad_s"]),
        )

    def crossover(self, omega_rad_s: float) -> float:
        """ωc [rad/s] for the link frequency w [rad/s]."""
        if self.rule == "scaled":
            return self.crossover_ratio * omega_rad_s
        return self.paper_crossover_rad_s

    def gains(self, omega_rad_s: float) -> tuple[float, float, float]:
        """(α, Kd, ωc) for w [rad/s]; TuningError (a ValueError) if ωc ≤ w (paper rule, light
        payload)."""
        wc = self.crossover(omega_rad_s)
        alpha, kd = gains(self.phase_margin_deg, wc, omega_rad_s)
        return alpha, kd, wc


class Gains(NamedTuple):
    """What a tuning gives the predictor: α, Kd, F's Tf [s] and denominator order, and the
    (α, Kd) of the set point's reference model (None: the set point goes through the feedback)."""

    alpha: float
    kd: float
    filter_tf_s: float
    filter_order: int
    reference: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class Tunings:
    """The performance tuning (hil.toml [tuning], smith.filter_tf_s, smith.filter_order) of
    R = Kd·s^α and of F, and the pre-lock one ([tuning.prelock], scaled rule; None when
    disabled: the paper's behaviour, the performance tuning from the start)."""

    performance: TuningRule
    performance_f: tuple[float, int]  # F's Tf [s] and order
    prelock: TuningRule | None
    prelock_f: tuple[float, int]
    prelock_reference: bool = True  # the set point follows the performance tuning on the model

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> Tunings:
        """Read [tuning], [tuning.prelock], smith.filter_tf_s and smith.filter_order of the
        parsed hil.toml."""
        perf, s = TuningRule.from_config(cfg), cfg["smith"]
        p = cfg["tuning"]["prelock"]
        prelock = TuningRule("scaled", float(p["phase_margin_deg"]), float(p["crossover_ratio"]),
                             perf.paper_crossover_rad_s) if p["enabled"] else None
        return cls(perf, (float(s["filter_tf_s"]), int(s["filter_order"])), prelock,
                   (float(p["filter_tf_s"]), int(p["filter_order"])),
                   bool(p["reference_model"]))

    @property
    def max_tf_s(self) -> float:
        """The largest Tf [s] either tuning gives F (sizes the predictor's history)."""
        if self.prelock is None:
            return self.performance_f[0]
        return max(self.performance_f[0], self.prelock_f[0])

    def gains(self, omega_rad_s: float, identified: bool) -> Gains:
        """The gains at ŵ [rad/s]: the performance tuning's once ``identified`` (ω and τ locked
        since the start or the last error restart) or without a pre-lock tuning, else the
        pre-lock one's, with the performance gains as the set point's reference model if
        ``prelock_reference``. TuningError (a ValueError) as :meth:`TuningRule.gains`."""
        perf_alpha, perf_kd, _ = self.performance.gains(omega_rad_s)
        if identified or self.prelock is None:
            return Gains(perf_alpha, perf_kd, *self.performance_f)
        alpha, kd, _ = self.prelock.gains(omega_rad_s)
        reference = (perf_alpha, perf_kd) if self.prelock_reference else None
        return Gains(alpha, kd, *self.prelock_f, reference)


@dataclass(frozen=True, slots=True)
class Crossing:
    """One |L(jω)| = 1 crossing: frequency [rad/s], ∠L in (−180, 180] [deg], margin [deg].

    margin = 180 − |∠L|, the angular distance of L from the critical point −1.
    """

    omega_rad_s: float
    phase_deg: float
    margin_deg: float


@dataclass(frozen=True, slots=True)
class Design:
    """Result of :func:`design`; phase margin and crossover are those of the worst crossing."""

    alpha: float
    kd: float
    phase_margin_deg: float
    crossover_rad_s: float
    damping: float
    pole: complex
    crossings: tuple[Crossing, ...]
    omega_rad_s: float
    ts_s: float
    fractional: FractionalSettings
    mu_s: float | None


def plant_response(w: np.ndarray, omega_rad_s: float, mu_s: float | None) -> np.ndarray:
    """G_θ(jω) [·M(jω)] on a frequency grid [rad/s] (continuous; infinite at ω = w)."""
    w = np.asarray(w, dtype=float)
    w2 = omega_rad_s * omega_rad_s
    with np.errstate(divide="ignore"):
        g = w2 / (w2 - w * w) + 0j
    if mu_s is not None:
        g = g / (1.0 + 1j * mu_s * w) ** 2
    return g


def loop_response(
    w: np.ndarray,
    alpha: float,
    kd: float,
    omega_rad_s: float,
    ts_s: float,
    fractional: FractionalSettings,
    mu_s: float | None = None,
) -> np.ndarray:
    """L(ω) = Kd·D_d(e^(jωTs))·G_θ(jω) [·M(jω)] on a grid [rad/s]."""
    d = FractionalDerivative.from_settings(alpha, ts_s, fractional)
    return kd * d.frequency_response(w) * plant_response(w, omega_rad_s, mu_s)


def default_grid(omega_rad_s: float, ts_s: float, n: int = 20000) -> np.ndarray:
    """Log grid from 1e-3 rad/s to just below Nyquist, never hitting ω = w exactly."""
    w = np.logspace(-3.0, math.log10(0.999 * math.pi / ts_s), n)
    return w[np.abs(w - omega_rad_s) > 1e-9 * omega_rad_s]


def crossings(
    alpha: float,
    kd: float,
    omega_rad_s: float,
    ts_s: float,
    fractional: FractionalSettings,
    mu_s: float | None = None,
    w: np.ndarray | None = None,
) -> tuple[Crossing, ...]:
    """All |L| = 1 crossings on the grid, refined by Brent's method on log|L|."""
    grid = default_grid(omega_rad_s, ts_s) if w is None else np.asarray(w, dtype=float)

    def log_mag(x: np.ndarray | float) -> np.ndarray:
        lw = loop_response(np.atleast_1d(x), alpha, kd, omega_rad_s, ts_s, fractional, mu_s)
        return np.log(np.abs(lw))

    lm = log_mag(grid)
    idx = np.nonzero(np.sign(lm[:-1]) * np.sign(lm[1:]) < 0)[0]
    out = []
    for i in idx:
        lo, hi = grid[i], grid[i + 1]
        if lo < omega_rad_s < hi:
            continue  # the resonance pole, not a crossing
        wx = dsp.brentq(lambda x: float(log_mag(x)[0]), lo, hi, xtol=1e-12, rtol=1e-12)
        lx = loop_response(np.array([wx]), alpha, kd, omega_rad_s, ts_s, fractional, mu_s)[0]
        ph = math.degrees(math.atan2(lx.imag, lx.real))
        out.append(Crossing(float(wx), ph, 180.0 - abs(ph)))
    return tuple(out)


def closed_loop_roots(alpha: float, kd: float, omega_rad_s: float) -> tuple[complex, ...]:
    """Roots with Im ≥ 0 of s² + Kd w² s^α + w² = 0 on the principal sheet (|arg s| < π).

    Newton's method in z = s/w (z² + κ z^α + 1 = 0, κ = Kd w^α) from a polar grid of starts.
    """
    kappa = kd * omega_rad_s**alpha
    r = np.logspace(-3.0, 3.0, 61)
    th = np.linspace(0.02, math.pi - 0.02, 48)
    z = (r[:, None] * np.exp(1j * th[None, :])).ravel()
    for _ in range(100):
        za = np.exp(alpha * np.log(z))
        f = z * z + kappa * za + 1.0
        fp = 2.0 * z + kappa * alpha * za / z
        z = z - f / fp
        z = np.where(np.abs(z) < 1e-12, 1e-12 + 0j, z)
    ok = np.isfinite(z)
    z = z[ok]
    res = np.abs(z * z + kappa * np.exp(alpha * np.log(z)) + 1.0)
    keep = (res < 1e-10) & (np.abs(np.angle(z)) < math.pi - 1e-9) & (z.imag >= -1e-12)
    roots: list[complex] = []
    for zi in z[keep]:
        if all(abs(zi - q) > 1e-7 * max(1.0, abs(q)) for q in roots):
            roots.append(complex(zi))
    return tuple(sorted((omega_rad_s * q for q in roots), key=lambda s: s.imag))


def least_damped_root(alpha: float, kd: float, omega_rad_s: float) -> tuple[complex, float]:
    """(root, ζ) of the least-damped closed-loop root, ζ = −Re s/|s| (negative if unstable)."""
    roots = closed_loop_roots(alpha, kd, omega_rad_s)
    if not roots:
        raise TuningError(f"tuning: no closed-loop root found for alpha = {alpha}, kd = {kd}")
    zetas = [-s.real / abs(s) for s in roots]
    i = int(np.argmin(zetas))
    return roots[i], zetas[i]


def design(
    phase_margin_deg: float,
    crossover_rad_s: float,
    omega_rad_s: float,
    ts_s: float,
    fractional: FractionalSettings,
    mu_s: float | None = None,
) -> Design:
    """Eq. 32 gains and their analysis on the discretised loop (M included if mu_s is given)."""
    alpha, kd = gains(phase_margin_deg, crossover_rad_s, omega_rad_s)
    xs = crossings(alpha, kd, omega_rad_s, ts_s, fractional, mu_s)
    worst = min(xs, key=lambda c: c.margin_deg) if xs else None
    pole, zeta = least_damped_root(alpha, kd, omega_rad_s)
    return Design(
        alpha=alpha,
        kd=kd,
        phase_margin_deg=worst.margin_deg if worst else math.inf,
        crossover_rad_s=worst.omega_rad_s if worst else math.nan,
        damping=zeta,
        pole=pole,
        crossings=xs,
        omega_rad_s=omega_rad_s,
        ts_s=ts_s,
        fractional=fractional,
        mu_s=mu_s,
    )


def design_from_config(
    cfg: dict[str, Any], omega_rad_s: float, with_motor: bool = False, ts_s: float | None = None
) -> Design:
    """:func:`design` with hil.toml [tuning], [fractional] (and smith.mu0_s if with_motor);
    Ts [s] defaults to the rig tick."""
    rule = TuningRule.from_config(cfg)
    return design(
        rule.phase_margin_deg,
        rule.crossover(omega_rad_s),
        omega_rad_s,
        resolve_ts(ts_s),
        FractionalSettings.from_config(cfg),
        cfg["smith"]["mu0_s"] if with_motor else None,
    )


def nyquist(d: Design, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(ω grid [rad/s], complex L) of a design, for Fig. 8."""
    grid = default_grid(d.omega_rad_s, d.ts_s, 4000) if w is None else np.asarray(w, dtype=float)
    lw = loop_response(grid, d.alpha, d.kd, d.omega_rad_s, d.ts_s, d.fractional, d.mu_s)
    return grid, lw
