"""The output-error fit problem (MATH.md §3; controller/estimator_delay/fit.py)."""

import numpy as np
from scipy.signal import cont2discrete

from controller.estimator_delay import motor_foh_filter
from tests.controller.estimator_delay.traces import TS


def test_foh_motor_filter_matches_scipy() -> None:
    for mu in (0.002, 0.03, 0.2):
        b, a = motor_foh_filter(mu, TS)
        bd, ad, _ = cont2discrete(([1.0], [mu * mu, 2 * mu, 1.0]), TS, method="foh")
        assert np.allclose(b, np.ravel(bd)[-3:], rtol=1e-9, atol=1e-14)
        assert np.allclose(a, ad, rtol=1e-12)

