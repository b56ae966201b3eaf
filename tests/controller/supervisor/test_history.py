"""Input-history ring of (θm*, θm) (MATH.md §9.5; controller/supervisor/history.py)."""

from __future__ import annotations

import math

import pytest

from controller.supervisor import InputHistory


def test_empty_history() -> None:
    h = InputHistory(4)
    assert len(h) == 0 and h.samples() == ([], []) and math.isnan(h.last_theta_m)


def test_partly_filled_history_is_read_in_order() -> None:
    h = InputHistory(4)
    for k in range(3):
        h.push(float(k), 10.0 + k)
    assert len(h) == 3 and h.samples() == ([0.0, 1.0, 2.0], [10.0, 11.0, 12.0])
    assert h.last_theta_m == 12.0


@pytest.mark.parametrize("pushed", [4, 5, 7, 8, 11])
def test_full_history_keeps_the_last_samples_oldest_first(pushed: int) -> None:
    h = InputHistory(4)
    for k in range(pushed):
        h.push(float(k), -float(k))
    u, theta = h.samples()
    assert len(h) == 4
    assert u == [float(k) for k in range(pushed - 4, pushed)]
    assert theta == [-x for x in u] and h.last_theta_m == -(pushed - 1.0)


def test_samples_are_copies() -> None:
    h = InputHistory(2)
    for k in range(3):
        h.push(float(k), float(k))
    u, _ = h.samples()
    u[0] = 99.0
    assert h.samples()[0] == [1.0, 2.0]


def test_size_must_be_positive() -> None:
    with pytest.raises(ValueError, match="size"):
        InputHistory(0)
