"""controller.takeover: the core's reference while the drive is not engaged and when it is again."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.takeover import TakeOver, quintic
from protocol.timing import TS_S
from tests.controller.sil import load_cfg

SPEED, SMALL = 1.25, 0.03


def takeover() -> TakeOver:
    return TakeOver(TS_S, SPEED, SMALL)


def test_the_defaults_come_from_hil_toml() -> None:
    t = TakeOver.from_config(load_cfg(), TS_S)
    assert (t.speed_rad_s, t.step_below_rad) == (1.25, 0.03)


def test_while_not_engaged_the_arm_is_held_where_it_was_found() -> None:
    t = takeover()
    values = [t.reference(r, False, 0.5 + 1e-4 * k) for k, r in enumerate([None, 0.0, 0.3, 0.1])]
    assert values == [0.5] * 4 and t.tracking and not t.jumped


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_engaging_blends_from_the_arm_to_the_operator_without_a_step(start: float,
                                                                     target: float) -> None:
    t = takeover()
    t.reference(target, False, start)
    values = [t.reference(target, True, start)]
    while values[-1] != target and len(values) < 10_000:
        values.append(t.reference(target, True, start))
    gap = abs(target - start)
    if gap < SMALL:
        assert values == [target] and t.jumped  # the supervisor is told
        return
    n = math.ceil(gap / SPEED / TS_S - 1e-9)
    assert len(values) == n and not t.tracking
    steps = np.abs(np.diff([start, *values]))
    assert steps.max() <= 1.875 * SPEED * TS_S * (1 + 1e-9) + 1e-12  # the quintic's peak speed
    assert steps[0] <= gap * quintic(1 / n) + 1e-12, "no step at the enable"
    assert np.all(np.diff(values) * np.sign(target - start) >= -1e-15), "monotonic"


def test_a_small_gap_is_taken_at_once_and_told() -> None:
    told: list[float] = []
    t = TakeOver(TS_S, SPEED, SMALL, told.append)
    t.reference(None, False, 0.001)
    assert t.reference(0.0, True, 0.001) == 0.0 and t.jumped
    assert t.reference(0.0, True, 0.001) == 0.0 and not t.jumped
    assert told == [0.0], "told once, with the reference jumped to"


def test_engaged_before_the_first_reference_holds_then_blends_into_it() -> None:
    t = takeover()
    assert t.reference(None, True, 0.5) == 0.5 and t.reference(None, True, 0.51) == 0.5
    first = t.reference(0.0, True, 0.51)
    assert 0.49 < first < 0.5
    for _ in range(1000):
        last = t.reference(0.0, True, 0.51)
    assert last == 0.0


def test_an_operator_moving_during_the_blend_is_followed_to_the_end() -> None:
    t = takeover()
    t.reference(0.0, False, 0.5)
    values = [t.reference(0.0 + 1e-3 * k, True, 0.5) for k in range(400)]
    assert values[-1] == pytest.approx(0.399, abs=1e-12)
    assert max(abs(a - b) for a, b in zip(values, values[1:], strict=False)) < 0.01


def test_a_fault_tracks_again_and_the_next_enable_blends_from_the_held_arm() -> None:
    t = takeover()
    t.reference(0.5, True, 0.0)
    for _ in range(500):
        t.reference(0.5, True, 0.5)
    assert t.reference(0.0, False, 0.52) == 0.5 and t.tracking  # held: not the new reference
    assert abs(t.reference(0.0, True, 0.52) - 0.52) < 1e-3  # from the arm, not from 0.5


def test_bad_settings_are_refused() -> None:
    for args in ((0.0, 1.0, 0.0), (TS_S, 0.0, 0.0), (TS_S, 1.0, -1.0), (TS_S, math.nan, 0.0)):
        with pytest.raises(ValueError, match="takeover"):
            TakeOver(*args)
