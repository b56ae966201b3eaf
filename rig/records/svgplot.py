"""Line charts written as SVG for the run reports: axes in a grid, lines, spans, reference lines,
linear or logarithmic y, ticks, grid, legend and titles; pure text, no plotting library.

A run report draws seven traces of ~2000 points each; matplotlib's import, text layout and
rasterising took 3 s of each ``hil sim`` for that, this module a few tens of ms. The figures stay
vectors: every point of a trace's min/max envelope (rig.runs.report.screen) is on the page.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SUFFIX = ".svg"
"""The file suffix of a figure."""
DPI = 90
"""Pixels per inch of a figure's size."""
FONT_PX = 11
COLORS = {"k": "#000000", "tab:blue": "#1f77b4", "tab:orange": "#ff7f0e",
          "tab:green": "#2ca02c", "tab:red": "#d62728", "0.5": "#808080", "0.6": "#999999"}
"""The colours the reports name (matplotlib's names for them), as SVG colours."""
DASHES = {"": "", "--": "6 3", ":": "1.5 2.5"}
MARGIN_PX = {"left": 64, "right": 14, "top": 26, "bottom": 38}
"""Room around each axes' plot area for tick labels, axis labels and its title."""
SUPTITLE_PX = 26
TICKS = 6
"""About how many ticks an axis gets."""


def color(name: str) -> str:
    return COLORS.get(name, name)


@dataclass
class Series:
    """A line, a span (x0 ≤ x ≤ x1, shaded) or a rule (a vertical or horizontal line)."""

    kind: str  # "line", "span", "vline", "hline"
    x: np.ndarray
    y: np.ndarray
    color: str
    width: float = 1.0
    dash: str = ""
    alpha: float = 1.0
    label: str | None = None


@dataclass
class Axes:
    """One plot area: what is drawn in it and its labels."""

    series: list[Series] = field(default_factory=list)
    title: str = ""
    xlabel: str = ""
    ylabel: str = ""
    log_y: bool = False

    def plot(self, x, y, color: str = "k", width: float = 1.0, dash: str = "",
             alpha: float = 1.0, label: str | None = None) -> None:
        self.series.append(Series("line", np.asarray(x, dtype=float),
                                  np.asarray(y, dtype=float), color, width, dash, alpha, label))

    def span(self, x0: float, x1: float, color: str, alpha: float = 0.15,
             label: str | None = None) -> None:
        self.series.append(Series("span", np.array([x0, x1], dtype=float), np.array([]),
                                  color, alpha=alpha, label=label))

    def vline(self, x: float, color: str, width: float = 1.0, dash: str = "",
              label: str | None = None) -> None:
        self.series.append(Series("vline", np.array([x], dtype=float), np.array([]), color,
                                  width, dash, label=label))

    def hline(self, y: float, color: str, width: float = 1.0, dash: str = "",
              label: str | None = None) -> None:
        self.series.append(Series("hline", np.array([]), np.array([y], dtype=float), color,
                                  width, dash, label=label))

    def set(self, title: str | None = None, xlabel: str | None = None,
            ylabel: str | None = None) -> None:
        self.title = self.title if title is None else title
        self.xlabel = self.xlabel if xlabel is None else xlabel
        self.ylabel = self.ylabel if ylabel is None else ylabel

    def x_range(self) -> tuple[float, float] | None:
        """The smallest and largest finite x of the lines and spans, None without any."""
        xs = [s.x for s in self.series if s.kind in ("line", "span", "vline") and s.x.size]
        return _finite_range(np.concatenate(xs)) if xs else None

    def y_range(self) -> tuple[float, float]:
        """The y limits: the lines' and horizontal rules' finite extent with a 5 % margin (on
        the log of it for a log axis)."""
        ys = [s.y for s in self.series if s.kind in ("line", "hline") and s.y.size]
        values = self._y(np.concatenate(ys)) if ys else np.array([])
        lo, hi = _finite_range(values) or (0.0, 1.0)
        if hi - lo <= 1e-12 * max(1.0, abs(hi)):
            lo, hi = lo - max(abs(lo) * 0.1, 0.5), hi + max(abs(hi) * 0.1, 0.5)
        pad = 0.05 * (hi - lo)
        return lo - pad, hi + pad

    def _y(self, y: np.ndarray) -> np.ndarray:
        if not self.log_y:
            return y
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(y > 0, np.log10(np.where(y > 0, y, 1.0)), np.nan)

    def render(self, left: float, top: float, width: float, height: float,
               xlim: tuple[float, float], clip_id: str) -> list[str]:
        """The SVG elements of these axes in the box (pixels) with the x limits ``xlim``."""
        ylim = self.y_range()
        box = _Box(left, top, width, height, xlim, ylim)
        out = [f'<clipPath id="{clip_id}"><rect x="{left:.1f}" y="{top:.1f}" '
               f'width="{width:.1f}" height="{height:.1f}"/></clipPath>']
        out += _grid_and_ticks(box, self.log_y)
        body = [self._element(s, box) for s in self.series]
        out.append(f'<g clip-path="url(#{clip_id})">{"".join(body)}</g>')
        out.append(f'<rect x="{left:.1f}" y="{top:.1f}" width="{width:.1f}" '
                   f'height="{height:.1f}" fill="none" stroke="#000" stroke-width="0.8"/>')
        out += self._labels(box)
        out += _legend(box, [s for s in self.series if s.label])
        return out

    def _element(self, s: Series, box: _Box) -> str:
        stroke = (f'stroke="{color(s.color)}" stroke-width="{s.width:g}" fill="none"'
                  + _dash(s)
                  + (f' stroke-opacity="{s.alpha:g}"' if s.alpha < 1 else ""))
        if s.kind == "span":
            x0, x1 = box.px(s.x)
            return (f'<rect x="{x0:.1f}" y="{box.top:.1f}" width="{max(x1 - x0, 0.5):.1f}" '
                    f'height="{box.height:.1f}" fill="{color(s.color)}" '
                    f'fill-opacity="{s.alpha:g}"/>')
        if s.kind == "vline":
            x = box.px(s.x)[0]
            return f'<path d="M{x:.1f} {box.top:.1f}V{box.top + box.height:.1f}" {stroke}/>'
        if s.kind == "hline":
            y = box.py(self._y(s.y))[0]
            return f'<path d="M{box.left:.1f} {y:.1f}H{box.left + box.width:.1f}" {stroke}/>'
        return f'<path d="{_path(box.px(s.x), box.py(self._y(s.y)))}" {stroke}/>'

    def _labels(self, box: _Box) -> list[str]:
        out = []
        if self.title:
            out.append(_text(box.left + box.width / 2, box.top - 8, self.title, "middle",
                             size=FONT_PX + 1))
        if self.xlabel:
            out.append(_text(box.left + box.width / 2, box.top + box.height + 32, self.xlabel,
                             "middle"))
        if self.ylabel:
            x, y = box.left - 50, box.top + box.height / 2
            out.append(f'<text x="{x:.1f}" y="{y:.1f}" text-anchor="middle" '
                       f'font-size="{FONT_PX}" transform="rotate(-90 {x:.1f} {y:.1f})">'
                       f'{html.escape(self.ylabel)}</text>')
        return out


class Figure:
    """A grid of axes, ``rows`` × ``cols``, of ``width_in`` × ``height_in`` inches at DPI."""

    def __init__(self, width_in: float, height_in: float, rows: int = 1, cols: int = 1,
                 sharex: bool = False) -> None:
        self.width, self.height = width_in * DPI, height_in * DPI
        self.grid = [[Axes() for _ in range(cols)] for _ in range(rows)]
        self.sharex = sharex
        self.title = ""

    def svg(self) -> str:
        """The figure as an SVG document."""
        rows, cols = len(self.grid), len(self.grid[0])
        top0 = SUPTITLE_PX if self.title else 0
        cell_w, cell_h = self.width / cols, (self.height - top0) / rows
        shared = _union([ax.x_range() for row in self.grid for ax in row])
        parts = [f'<rect width="{self.width:.0f}" height="{self.height:.0f}" fill="#fff"/>']
        if self.title:
            parts.append(_text(self.width / 2, 18, self.title, "middle", size=FONT_PX + 2))
        for i, row in enumerate(self.grid):
            for j, ax in enumerate(row):
                xlim = shared if self.sharex else _union([ax.x_range()])
                parts += ax.render(j * cell_w + MARGIN_PX["left"],
                                   top0 + i * cell_h + MARGIN_PX["top"],
                                   cell_w - MARGIN_PX["left"] - MARGIN_PX["right"],
                                   cell_h - MARGIN_PX["top"] - MARGIN_PX["bottom"],
                                   xlim, f"c{i}_{j}")
        return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.width:.0f}" '
                f'height="{self.height:.0f}" viewBox="0 0 {self.width:.0f} {self.height:.0f}" '
                f'font-family="sans-serif">{"".join(parts)}</svg>')

    def save(self, path: Path) -> Path:
        path.write_text(self.svg(), encoding="utf-8")
        return path


@dataclass(frozen=True)
class _Box:
    """A plot area in pixels and the data limits it shows."""

    left: float
    top: float
    width: float
    height: float
    xlim: tuple[float, float]
    ylim: tuple[float, float]

    def px(self, x: np.ndarray) -> np.ndarray:
        x0, x1 = self.xlim
        return self.left + (np.asarray(x, dtype=float) - x0) / (x1 - x0) * self.width

    def py(self, y: np.ndarray) -> np.ndarray:
        y0, y1 = self.ylim
        return self.top + (1.0 - (np.asarray(y, dtype=float) - y0) / (y1 - y0)) * self.height


def _finite_range(values: np.ndarray) -> tuple[float, float] | None:
    finite = values[np.isfinite(values)]
    return (float(finite.min()), float(finite.max())) if finite.size else None


def _union(ranges: list[tuple[float, float] | None]) -> tuple[float, float]:
    known = [r for r in ranges if r is not None]
    if not known:
        return 0.0, 1.0
    lo, hi = min(r[0] for r in known), max(r[1] for r in known)
    return (lo, hi) if hi > lo else (lo - 0.5, hi + 0.5)


def _path(px: np.ndarray, py: np.ndarray) -> str:
    """An SVG path through the points, broken where a value is not finite."""
    ok = np.isfinite(px) & np.isfinite(py)
    start = ok & ~np.concatenate(([False], ok[:-1]))
    return "".join(f"{'M' if s else 'L'}{x:.1f} {y:.1f}"
                   for x, y, s in zip(px[ok].tolist(), py[ok].tolist(), start[ok].tolist(),
                                      strict=True))


def _tick_step(lo: float, hi: float, count: int) -> float | None:
    """The round step (1, 2 or 5 × 10^k) giving about ``count`` ticks on [lo, hi]; None for an
    empty or infinite range."""
    raw = (hi - lo) / max(count, 1)
    if not math.isfinite(raw) or raw <= 0:
        return None
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


def nice_ticks(lo: float, hi: float, count: int = TICKS) -> list[float]:
    """Round tick values (1, 2 or 5 × 10^k apart) inside [lo, hi], about ``count`` of them."""
    step = _tick_step(lo, hi, count)
    if step is None:
        return [lo]
    first = math.ceil(lo / step - 1e-9)
    values = [k * step for k in range(first, math.floor(hi / step + 1e-9) + 1)]
    return [0.0 if abs(v) < step * 1e-9 else v for v in values]


def tick_label(value: float, step: float) -> str:
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    return f"{value:.{decimals}f}"


def _linear_ticks(lo: float, hi: float) -> tuple[list[float], list[str]]:
    """Tick values on [lo, hi] and their labels, with as many decimals as the step needs."""
    step = _tick_step(lo, hi, TICKS) or 1.0
    values = nice_ticks(lo, hi)
    return values, [tick_label(v, step) for v in values]


def _log_ticks(lo: float, hi: float) -> tuple[list[float], list[str]]:
    """Ticks of a log axis on [lo, hi] (log10 of the values): the decades, or round values of
    the log within less than a decade."""
    decades = [float(k) for k in range(math.ceil(lo), math.floor(hi) + 1)]
    if len(decades) >= 2:
        return decades, [f"1e{int(k)}" for k in decades]
    values = nice_ticks(lo, hi)
    return values, [f"{10.0 ** v:.3g}" for v in values]


def _grid_and_ticks(box: _Box, log_y: bool) -> list[str]:
    out = []
    bottom = box.top + box.height
    xs, x_labels = _linear_ticks(*box.xlim)
    for label, px in zip(x_labels, box.px(np.array(xs)).tolist(), strict=True):
        out.append(f'<path d="M{px:.1f} {box.top:.1f}V{bottom:.1f}" stroke="#ddd"/>')
        out.append(_text(px, bottom + 14, label, "middle"))
    ys, y_labels = (_log_ticks if log_y else _linear_ticks)(*box.ylim)
    for label, py in zip(y_labels, box.py(np.array(ys)).tolist(), strict=True):
        out.append(f'<path d="M{box.left:.1f} {py:.1f}H{box.left + box.width:.1f}" '
                   'stroke="#ddd"/>')
        out.append(_text(box.left - 4, py + 4, label, "end"))
    return out


def _legend(box: _Box, labelled: list[Series]) -> list[str]:
    """The labelled series' key in the upper right corner of the plot area."""
    if not labelled:
        return []
    row = FONT_PX + 4
    width = 34 + 6.2 * max(len(s.label or "") for s in labelled)
    x0, y0 = box.left + box.width - width - 6, box.top + 6
    out = [f'<rect x="{x0:.1f}" y="{y0:.1f}" width="{width:.1f}" '
           f'height="{row * len(labelled) + 6:.1f}" fill="#fff" fill-opacity="0.8" '
           'stroke="#ccc"/>']
    for i, s in enumerate(labelled):
        y = y0 + 4 + row * i + row / 2
        if s.kind == "span":
            out.append(f'<rect x="{x0 + 6:.1f}" y="{y - 4:.1f}" width="20" height="8" '
                       f'fill="{color(s.color)}" fill-opacity="{s.alpha:g}"/>')
        else:
            out.append(f'<path d="M{x0 + 6:.1f} {y:.1f}h20" stroke="{color(s.color)}" '
                       f'stroke-width="{max(s.width, 1):g}"{_dash(s)}/>')
        out.append(_text(x0 + 30, y + 4, s.label or "", "start", size=FONT_PX - 1))
    return out


def _dash(s: Series) -> str:
    """The stroke-dasharray attribute of a dashed or dotted series, else nothing."""
    return f' stroke-dasharray="{DASHES[s.dash]}"' if DASHES.get(s.dash) else ""


def _text(x: float, y: float, text: str, anchor: str, size: int = FONT_PX) -> str:
    return (f'<text x="{x:.1f}" y="{y:.1f}" text-anchor="{anchor}" font-size="{size}">'
            f'{html.escape(text)}</text>')
