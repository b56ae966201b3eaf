"""Robustness maps: seeds and extra axes folded into the worst value and the pass share."""

from __future__ import annotations

import math

import numpy as np

from rig.sweep import grid, maps


def _rows() -> list[dict]:
    rows = []
    for cell in grid.cells([grid.parse_axis("plant.payload_kg=0.02,0.08"),
                            grid.parse_axis('smith.predictor="plain",filtered'),
                            grid.parse_axis("link.loss=0,0.1")], seeds=2, compare=True):
        v = dict(cell.values)
        overshoot = 100 * v["plant.payload_kg"] + 10 * v["link.loss"] + cell.seed
        rows.append({**v, "variant": cell.variant, "seed": cell.seed, "error": "",
                     "passed": overshoot < 4, "stable": True,
                     "moves.overshoot_pct_all_max": overshoot})
    rows[-1]["error"] = "ZeroDivisionError: ..."  # a failed cell is left out
    return rows


def test_fold_takes_the_worst_over_seeds_and_extra_axes_and_the_pass_share():
    axes = [grid.parse_axis("plant.payload_kg=0.02,0.08"),
            grid.parse_axis('smith.predictor="plain",filtered'),
            grid.parse_axis("link.loss=0,0.1")]
    worst = maps.fold(_rows(), axes, "main", "moves.overshoot_pct_all_max")
    assert worst.shape == (2, 2)
    assert math.isclose(worst[0, 0], 2 + 1 + 1) and math.isclose(worst[1, 1], 8 + 1 + 1)
    share = maps.fold(_rows(), axes, "main", "passed")
    assert share[0, 0] == 0.75 and share[1, 0] == 0.0
    compare = maps.fold(_rows(), axes, "compare", "moves.overshoot_pct_all_max")
    assert math.isclose(compare[1, 1], 8 + 1 + 0), "its worst row failed: the worst of the others"


def test_maps_are_drawn_for_one_and_two_axes_with_the_comparison(tmp_path):
    axes = [grid.parse_axis("plant.payload_kg=0.02,0.08"),
            grid.parse_axis('smith.predictor="plain",filtered'),
            grid.parse_axis("link.loss=0,0.1")]
    variants = {"main": "as configured", "compare": "smith.adaptive = False"}
    two = maps.draw(tmp_path, _rows(), axes, ("moves.overshoot_pct_all_max",), variants)
    assert [p.name for p in two] == ["map-passed.png", "map-stable.png",
                                     "map-moves.overshoot_pct_all_max.png"]
    (tmp_path / "one").mkdir()
    one = maps.draw(tmp_path / "one", _rows(), axes[:1], ("tau.lock_error_pct",), variants)
    assert [p.name for p in one] == ["map-passed.png", "map-stable.png"], \
        "a figure no row has is not drawn"
    assert all(p.stat().st_size > 1000 for p in two + one)
    assert np.isnan(maps.fold([], axes, "main", "passed")).all()
