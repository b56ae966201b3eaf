"""Sentinel of eq. 22 (MATH.md §5): j_min floor, latch, invalid estimates ignored, decimation."""

import math

import pytest

from controller.sentinel import Sentinel, min_samples


def samples_to_converge(sentinel: Sentinel, values, valids=None) -> int | None:
    """1-based index of the call at which the sentinel declares, None if it never does."""
    for i, x in enumerate(values):
        ok = True if valids is None else valids[i]
        if sentinel.update(x, ok).converged:
            return i + 1
    return None


def test_j_min_formula() -> None:
    assert min_samples(0.1, 1e-3) == pytest.approx(131.13, abs=0.01)
    assert math.ceil(min_samples(0.1, 1e-3)) == 132  # 0.264 s at 2 ms
    assert math.ceil(min_samples(0.2, 1e-3)) == 62


@pytest.mark.parametrize(("lam", "delta"), [(0.1, 1e-3), (0.2, 1e-3), (0.05, 1e-4)])
def test_constant_input_declares_exactly_at_the_floor(lam: float, delta: float) -> None:
    s = Sentinel(lam, lam, delta)
    n = samples_to_converge(s, [11.52] * 2000)
    # S_1 = |X_1| then S_j = |X|(1−λ2)^((j−1)/2): first j with ratio ≤ δ is 1 + ceil(j_min)
    assert n == 1 + math.ceil(min_samples(lam, delta))
    assert s.state.value == 11.52
    assert s.state.count == n


def test_first_ratio_is_one_and_negative_values_work() -> None:
    s = Sentinel(0.1, 0.1, 1e-3)
    assert s.update(-2.0).ratio == pytest.approx(1.0)
    assert samples_to_converge(s, [-2.0] * 500) == 132  # 132 more after the first


def test_latches_and_ignores_later_values() -> None:
    s = Sentinel(0.1, 0.1, 1e-3)
    samples_to_converge(s, [3.0] * 200)
    locked = s.state
    assert locked.converged and locked.value == 3.0
    for x in (100.0, -5.0, 0.0):
        assert s.update(x) == locked


def test_invalid_and_nonfinite_estimates_are_ignored() -> None:
    clean = samples_to_converge(Sentinel(0.1, 0.1, 1e-3), [5.0] * 400)
    values, valids = [], []
    for _ in range(400):
        values += [5.0, 1e6, math.nan]
        valids += [True, False, True]
    s = Sentinel(0.1, 0.1, 1e-3)
    noisy = samples_to_converge(s, values, valids)
    assert noisy == 3 * (clean - 1) + 1
    assert s.state.count == clean
    assert s.state.value == 5.0


def test_noisy_estimate_does_not_converge_early() -> None:
    s = Sentinel(0.1, 0.1, 1e-3)
    values = [10.0 * (1 + 0.01 * (-1) ** i) for i in range(2000)]  # ±1 % chatter
    assert samples_to_converge(s, values) is None
    assert s.state.ratio > 5e-3


def test_every_decimates_calls() -> None:
    s = Sentinel(0.2, 0.2, 1e-3, every=2)
    n = samples_to_converge(s, [0.46] * 1000)
    fed = 1 + math.ceil(min_samples(0.2, 1e-3))
    assert n == 2 * (fed - 1) + 1  # calls 1, 3, 5, ... are looked at
    assert s.state.count == fed


def test_reset_forgets_the_lock() -> None:
    s = Sentinel(0.1, 0.1, 1e-3)
    samples_to_converge(s, [1.0] * 200)
    s.reset()
    assert not s.converged and s.state.value is None and s.state.count == 0
    assert samples_to_converge(s, [2.0] * 200) == 133
    assert s.state.value == 2.0


@pytest.mark.parametrize("args", [(0.0, 0.1, 1e-3), (0.1, 1.0, 1e-3), (0.1, 0.1, 0.0),
                                  (0.1, 0.1, 1e-3, 0)])
def test_rejects_bad_parameters(args) -> None:
    with pytest.raises(ValueError):
        Sentinel(*args)
