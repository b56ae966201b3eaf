"""The output-error fit problem (MATH.md §3; controller/estimator_delay/fit.py)."""

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from controller.estimator_delay import motor_foh_filter
from controller.estimator_delay.fit import SEPARATION_S, delay_contrast
from tests.controller.estimator_delay.traces import TS


def test_foh_motor_filter_matches_scipy() -> None:
    for mu in (0.002, 0.03, 0.2):
        b, a = motor_foh_filter(mu, TS)
        bd, ad, _ = cont2discrete(([1.0], [mu * mu, 2 * mu, 1.0]), TS, method="foh")
        assert np.allclose(b, np.ravel(bd)[-3:], rtol=1e-9, atol=1e-14)
        assert np.allclose(a, ad, rtol=1e-12)



def test_the_delay_contrast_is_the_second_minimum_over_the_best() -> None:
    """Residual profiles over the delay grid: the contrast compares the best minimum with the
    best other one more than SEPARATION_S away (net of the allowance); a single basin has none;
    a dip within the separation of the best is the same delay."""
    d = np.arange(750) * TS
    one = 100.0 * (d - 0.8) ** 2 + 1.0
    assert delay_contrast(one, TS, 0.0) == (pytest.approx(0.8), math.inf)
    two = np.minimum(one, 100.0 * (d - 0.5) ** 2 + 4.0)
    best, contrast = delay_contrast(two, TS, 0.0)
    assert best == pytest.approx(0.8) and contrast == pytest.approx(2.0)
    assert delay_contrast(two, TS, 0.75)[1] == pytest.approx(math.sqrt(3.25 / 0.25))
    near = one.copy()
    dip = round((0.8 + 0.6 * SEPARATION_S) / TS)
    near[dip] = near[dip - 1] - 1e-3  # a local minimum of its own, within the separation
    assert near[dip] < min(near[dip - 1], near[dip + 1]) and near[dip] > one.min()
    assert delay_contrast(near, TS, 0.0)[1] == math.inf
