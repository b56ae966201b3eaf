"""Nyquist plot of the designed loop (paper Fig. 8, MATH.md §6) written to a PNG file.

The only module of the design analysis that does I/O; the data come from
:func:`controller.tuning.nyquist`. Axes are L(jω) (dimensionless), ω in rad/s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from controller.tuning import Design, nyquist, plant_response

LIMIT = 3.0  # half-width of the plotted window around the origin


def plot_nyquist(d: Design, path: str | Path, w: np.ndarray | None = None) -> Path:
    """Draw L(jω) for R = 1 and for R = Kd·D^α, the unit circle and −1; save a PNG at path."""
    grid, lw = nyquist(d, w)
    g = plant_response(grid, d.omega_rad_s, d.mu_s)
    fig = Figure(figsize=(6.0, 6.0))
    ax = fig.add_subplot()
    th = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), color="0.7", lw=0.8, label="|L| = 1")
    ax.plot(_clip(g).real, _clip(g).imag, color="tab:blue", label="R = 1")
    ax.plot(_clip(lw).real, _clip(lw).imag, color="tab:red",
            label=f"R = {d.kd:.4g}·s^{d.alpha:.3g}")
    ax.plot([-1.0], [0.0], "k+", ms=12, mew=2, label="−1")
    for c in d.crossings:
        z = np.exp(1j * np.radians(c.phase_deg))
        ax.plot([z.real], [z.imag], "o", color="tab:red", mfc="none")
        ax.annotate(f"{c.omega_rad_s:.2f} rad/s, PM {c.margin_deg:.1f}°", (z.real, z.imag),
                    textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_xlim(-LIMIT, LIMIT)
    ax.set_ylim(-LIMIT, LIMIT)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.set_xlabel("Re L(jω)")
    ax.set_ylabel("Im L(jω)")
    ax.set_title(f"Nyquist, w = {d.omega_rad_s:.3g} rad/s, ζ = {d.damping:.3f}")
    ax.legend(loc="lower left", fontsize=8)
    out = Path(path)
    fig.savefig(out, dpi=100)
    return out


def _clip(z: np.ndarray) -> np.ndarray:
    """NaN out points far outside the window so the curve does not streak across it."""
    z = np.asarray(z, dtype=complex).copy()
    z[np.abs(z) > 10.0 * LIMIT] = np.nan
    return z
