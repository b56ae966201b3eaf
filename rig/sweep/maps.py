"""Robustness maps of a sweep: for one grid key a line plot per figure, for two (or more: the
first two, the worst over the others) a heatmap per figure with the contour of the cells where
every seed passed; the comparison variant beside the main one, on the same colour scale.

Seeds are folded into the worst value of a figure (all figures mapped are smaller-is-better)
and the share of seeds that passed; a cell that raised an error is blank.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import colors, patheffects  # noqa: E402

from rig.sweep.grid import Axis  # noqa: E402

MAPPED = (
    "moves.overshoot_pct_all_max", "moves.overshoot_pct_max", "moves.final_ripple_rad_max",
    "moves.settling_excess_s_max", "omega.lock_after_onset_s", "tau.lock_after_onset_s",
    "omega.lock_error_pct", "tau.lock_error_pct",
)
"""The figures drawn (besides the pass and stability shares), when a sweep computed them."""
SHARES = {"passed": "share of seeds passing every expectation",
          "stable": "share of seeds stable (tip at rest after every move, no drive fault)"}
ANNOTATE_MAX = 12  # cells per axis up to which every cell shows its value
DPI = 100
LOG_DECADES = 2.0  # a figure spanning more than this many decades is drawn on a log scale


def fold(rows: list[dict[str, Any]], axes: list[Axis], variant: str, name: str) -> np.ndarray:
    """``name`` over the first one or two axes for ``variant``: the share of rows that are true
    for a verdict (SHARES), else the worst (largest) value; nan where no row has one."""
    shape = tuple(len(a.values) for a in axes[:2])
    index = [{_key(v): i for i, v in enumerate(a.values)} for a in axes[:2]]
    groups: dict[tuple[int, ...], list[Any]] = {}
    for row in rows:
        if row.get("variant") != variant or row.get("error"):
            continue
        at = tuple(index[j][_key(row[a.key])] for j, a in enumerate(axes[:2]))
        groups.setdefault(at, []).append(row.get(name))
    out = np.full(shape, np.nan)
    for at, values in groups.items():
        if name in SHARES:
            out[at] = float(np.mean([bool(v) for v in values]))
        else:
            nums = [float(v) for v in values if v is not None]
            out[at] = max(nums) if nums else np.nan
    return out


def draw(folder: Path, rows: list[dict[str, Any]], axes: list[Axis], figures: tuple[str, ...],
         variants: dict[str, str]) -> list[Path]:
    """Draw every map into ``folder``; ``variants``: variant -> its label. Returns the PNGs, the
    pass map first."""
    names = [*SHARES, *(f for f in dict.fromkeys((*MAPPED, *figures)) if f in figures)]
    passed = {v: fold(rows, axes, v, "passed") for v in variants}
    out = []
    for name in names:
        data = {v: fold(rows, axes, v, name) for v in variants}
        if all(np.isnan(d).all() for d in data.values()):
            continue
        draw_one = _line if len(axes) == 1 else _heat
        out.append(draw_one(folder / f"map-{name}.png", name, axes, data, passed, variants,
                            fold_note(axes)))
    return out


def fold_note(axes: list[Axis]) -> str:
    """How seeds and extra axes are folded, for a title."""
    extra = [a.key for a in axes[2:]]
    return "worst over seeds" + (" and " + ", ".join(extra) if extra else "")


def _line(path: Path, name: str, axes: list[Axis], data: dict[str, np.ndarray],
          passed: dict[str, np.ndarray], variants: dict[str, str], note: str) -> Path:
    """Filled markers: every seed passed there; hollow: not."""
    axis = axes[0]
    x = np.array(axis.values, dtype=float) if axis.numeric else np.arange(len(axis.values))
    fig, ax = plt.subplots(figsize=(7, 4))
    for variant, values in data.items():
        (line,) = ax.plot(x, values, "-", label=variants[variant])
        ok = passed[variant] >= 1.0
        ax.plot(x[ok], values[ok], "o", color=line.get_color())
        ax.plot(x[~ok], values[~ok], "o", mfc="none", color=line.get_color())
    if not axis.numeric:
        ax.set_xticks(x, [str(v) for v in axis.values])
    if _log_scale([d for d in data.values()]):
        ax.set_yscale("log")
    ax.set_xlabel(axis.key)
    ax.set_ylabel(_label(name))
    ax.set_title(f"{name} ({note})", fontsize=9)
    ax.grid(True, alpha=0.3)
    if len(data) > 1:
        ax.legend(fontsize=8)
    return _save(fig, path)


def _heat(path: Path, name: str, axes: list[Axis], data: dict[str, np.ndarray],
          passed: dict[str, np.ndarray], variants: dict[str, str], note: str) -> Path:
    """Black contour: the boundary of the cells where every seed passed."""
    xa, ya = axes[0], axes[1]
    fig, panels = plt.subplots(1, len(data), figsize=(5.2 * len(data) + 1.2, 4.4), squeeze=False)
    norm = _norm(name, list(data.values()))
    image = None
    for ax, (variant, values) in zip(panels[0], data.items(), strict=True):
        grid = values.T  # rows: the second axis
        image = ax.imshow(grid, origin="lower", aspect="auto", norm=norm,
                          cmap="RdYlGn" if name in SHARES else "viridis_r")
        contour_passed(ax, passed[variant])
        _annotate(ax, grid, name)
        ax.set_xticks(range(len(xa.values)), [_tick(v) for v in xa.values], rotation=45,
                      fontsize=7)
        ax.set_yticks(range(len(ya.values)), [_tick(v) for v in ya.values], fontsize=7)
        ax.set_xlabel(xa.key)
        ax.set_ylabel(ya.key)
        ax.set_title(variants[variant], fontsize=9)
    fig.colorbar(image, ax=panels[0].tolist(), label=_label(name))
    fig.suptitle(f"{name} ({note})", fontsize=10)
    return _save(fig, path)


def contour_passed(ax: Any, passed_share: np.ndarray) -> None:
    """The boundary of the cells where every seed passed (drawn on the heatmap's grid)."""
    every = (passed_share.T >= 1.0).astype(float)
    if min(every.shape) > 1 and 0.0 < every.sum() < every.size:
        ax.contour(every, levels=[0.5], colors="black", linewidths=1.5)


def _annotate(ax: Any, grid: np.ndarray, name: str) -> None:
    if max(grid.shape) > ANNOTATE_MAX:
        return
    for (j, i), v in np.ndenumerate(grid):
        text = "—" if math.isnan(v) else (f"{v:.0%}" if name in SHARES else f"{v:.3g}")
        ax.text(i, j, text, ha="center", va="center", fontsize=6, color="black",
                path_effects=[patheffects.withStroke(linewidth=2, foreground="white")])


def _norm(name: str, arrays: list[np.ndarray]) -> colors.Normalize:
    if name in SHARES:
        return colors.Normalize(0.0, 1.0)
    finite = np.concatenate([a[np.isfinite(a)] for a in arrays]) if arrays else np.array([])
    if finite.size == 0:
        return colors.Normalize(0.0, 1.0)
    lo, hi = float(finite.min()), float(finite.max())
    if _log_scale(arrays):
        return colors.LogNorm(max(lo, hi * 10 ** -6, 1e-12), hi)
    return colors.Normalize(lo, hi if hi > lo else lo + 1.0)


def _log_scale(arrays: list[np.ndarray]) -> bool:
    finite = np.concatenate([a[np.isfinite(a) & (a > 0)] for a in arrays])
    return finite.size > 1 and math.log10(finite.max() / finite.min()) > LOG_DECADES


def _label(name: str) -> str:
    return SHARES.get(name, name)


def _tick(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _key(v: Any) -> str:
    """A grid value as a lookup key (a value read back from results.csv is a float or text)."""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int | float):
        return repr(float(v))
    return str(v)


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path
