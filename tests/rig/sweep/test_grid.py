"""Grid axes of hil sweep (``--grid``, ``[sweep.grid]``) and the cells they span."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from protocol.errors import ConfigError
from rig.sweep import grid


@given(start=st.floats(-1e3, 1e3), stop=st.floats(-1e3, 1e3), count=st.integers(2, 50))
def test_a_range_spans_count_values_from_start_to_stop(start, stop, count):
    assume(abs(stop - start) > 1e-6 * count)
    axis = grid.parse_axis(f"plant.payload_kg={start!r}:{stop!r}:{count}")
    assert len(axis.values) == count
    assert math.isclose(axis.values[0], start, abs_tol=1e-9)
    assert math.isclose(axis.values[-1], stop, rel_tol=1e-9, abs_tol=1e-9)
    steps = [b - a for a, b in zip(axis.values, axis.values[1:], strict=False)]
    assert all(math.isclose(s, steps[0], abs_tol=1e-9) for s in steps)


def test_a_range_reads_as_written():
    assert grid.parse_axis("link.loss=0:0.1:3").values == (0.0, 0.05, 0.1)
    assert grid.parse_axis("smith.tau0_s=0.1:0.3:3").values == (0.1, 0.2, 0.3)


@given(st.lists(st.integers(-10**6, 10**6), min_size=1, max_size=8, unique=True))
def test_a_list_keeps_its_values_and_order(values):
    axis = grid.parse_axis("bus.port=" + ",".join(map(str, values)))
    assert axis.values == tuple(values) and axis.numeric


def test_values_are_toml_values():
    axis = grid.parse_axis('smith.predictor="plain",filtered')
    assert axis.values == ("plain", "filtered") and not axis.numeric
    assert grid.parse_axis("smith.adaptive=true,false").values == (True, False)


@pytest.mark.parametrize(("item", "words"), [
    ("plant.payload=0.1,0.2", "unknown key (did you mean plant.payload_kg?)"),
    ("plant.payload_kg", "expected KEY=V1,V2"),
    ("plant.payload_kg=", "expected KEY=V1,V2"),
    ("plant.payload_kg=0.1:0.2:0", "count of start:stop:count must be an integer in [1, 1000]"),
    ("plant.payload_kg=0.1:x:3", "start and stop of start:stop:count must be numbers"),
    ("plant.payload_kg=0.1,,0.2", "needs at least one value"),
    ("plant.payload_kg=0.1,0.1", "lists a value twice"),
    ("gauge.seed=1,2", "a seed is swept with --seeds N"),
    ("link.loss=0.1:0.1:3", "start and stop of start:stop:count are equal"),
])
def test_a_bad_axis_is_one_line_naming_it(item, words):
    with pytest.raises(ConfigError) as err:
        grid.parse_axis(item)
    assert words in str(err.value) and str(err.value).startswith("--grid")


def test_cells_span_the_grid_seeds_and_variants_last_axis_fastest():
    axes = [grid.parse_axis("plant.payload_kg=0.04,0.06"), grid.parse_axis("link.loss=0,0.1")]
    cells = grid.cells(axes, seeds=2, compare=True)
    assert len(cells) == 2 * 2 * 2 * 2
    assert [dict(c.values)["link.loss"] for c in cells[:8:4]] == [0, 0.1]
    assert [(c.seed, c.variant) for c in cells[:4]] == [
        (0, "main"), (0, "compare"), (1, "main"), (1, "compare")]
    base = {"gauge": {"seed": 5}, "link": {"seed": 9}}
    over = cells[3].overrides(base, {"smith.adaptive": False})
    assert over == {"plant.payload_kg": 0.04, "link.loss": 0, "smith.adaptive": False,
                    "gauge.seed": 6, "link.seed": 10}
    with pytest.raises(ConfigError, match="is given twice"):
        grid.cells([axes[0], axes[0]], 1, False)
