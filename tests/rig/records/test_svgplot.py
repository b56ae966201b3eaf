"""rig.records.svgplot: a figure is valid SVG, every finite point of a line is drawn where its
value puts it, gaps break the line, and the ticks are round values inside the limits."""

from __future__ import annotations

import math
import re
from xml.etree import ElementTree

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rig.records.svgplot import MARGIN_PX, Figure, nice_ticks

NS = {"s": "http://www.w3.org/2000/svg"}


def _paths(svg: str, colour: str) -> list[list[tuple[float, float]]]:
    """The point runs (one per M) of the lines (M/L paths) stroked in ``colour``."""
    root = ElementTree.fromstring(svg)
    runs = []
    for el in root.iterfind(".//s:path", NS):
        if el.get("stroke") == colour and not re.search(r"[^ML\d. -]", el.get("d")):
            for part in re.findall(r"M[^M]*", el.get("d")):
                nums = [float(v) for v in re.findall(r"-?\d+\.?\d*", part)]
                runs.append(list(zip(nums[0::2], nums[1::2], strict=True)))
    return runs


def test_a_line_is_drawn_point_for_point_and_broken_at_nan():
    fig = Figure(10, 4)
    ax = fig.grid[0][0]
    x = np.linspace(0.0, 10.0, 101)
    y = np.sin(x)
    y[40:45] = np.nan
    ax.plot(x, y, "tab:blue", label="sin")
    ax.set(title="a <title> & more", xlabel="t [s]", ylabel="θ [rad]")
    svg = fig.svg()
    runs = _paths(svg, "#1f77b4")
    lines = runs
    assert [len(r) for r in lines] == [40, 56], "two runs around the gap"
    width = 10 * 90 - MARGIN_PX["left"] - MARGIN_PX["right"]
    first, last = lines[0][0], lines[1][-1]
    assert math.isclose(first[0], MARGIN_PX["left"], abs_tol=0.06)
    assert math.isclose(last[0], MARGIN_PX["left"] + width, abs_tol=0.06)
    ys = [p[1] for r in lines for p in r]
    top, bottom = MARGIN_PX["top"], 4 * 90 - MARGIN_PX["bottom"]
    assert top < min(ys) < max(ys) < bottom, "inside the plot area, with its margin"
    peak = lines[0][int(np.argmax(y[:40]))][1]
    assert peak == min(ys), "the largest value is drawn highest"
    assert "a &lt;title&gt; &amp; more" in svg and "θ [rad]" in svg


def test_axes_sharing_x_get_the_union_of_their_ranges():
    fig = Figure(10, 6, rows=2, sharex=True)
    fig.grid[0][0].plot([0.0, 5.0], [1.0, 2.0], "tab:blue")
    fig.grid[1][0].plot([2.0, 20.0], [1.0, 2.0], "tab:green")
    svg = fig.svg()
    blue, green = _paths(svg, "#1f77b4")[0], _paths(svg, "#2ca02c")[0]
    assert blue[0][0] == green[0][0] - (green[1][0] - green[0][0]) * 2 / 18
    assert blue[1][0] < green[1][0]


def test_a_log_axis_draws_positive_values_and_decade_ticks():
    fig = Figure(10, 4)
    ax = fig.grid[0][0]
    ax.log_y = True
    ax.plot([0.0, 1.0, 2.0, 3.0], [1e-3, 1e-1, 0.0, 10.0], "tab:blue")
    svg = fig.svg()
    assert [len(r) for r in _paths(svg, "#1f77b4")] == [2, 1], "the zero is a gap"
    assert all(f">1e{k}<" in svg for k in (-2, -1, 0, 1))


@given(st.floats(-1e6, 1e6), st.floats(1e-6, 1e6))
def test_ticks_are_round_and_inside_the_limits(lo, rel_span):
    span = rel_span * max(1.0, abs(lo))  # a range the axis can label: ≥ 1e-6 of its values
    hi = lo + span
    ticks = nice_ticks(lo, hi)
    assert 1 <= len(ticks) <= 12
    step = ticks[1] - ticks[0] if len(ticks) > 1 else None
    tol = 1e-9 * max(abs(lo), abs(hi), span)
    assert all(lo - tol <= t <= hi + tol for t in ticks)
    if step is not None:
        mantissa = step / 10 ** math.floor(math.log10(step))
        assert any(math.isclose(mantissa, m, rel_tol=1e-4) for m in (1, 2, 5, 10))
