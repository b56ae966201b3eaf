"""Band-limited fractional derivative D^α = s·s^(α−1) (MATH.md §6; §7 notes ii, iii)."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy import signal

from controller.fractional import FractionalDerivative, FractionalSettings, oustaloup_zpk
from protocol.timing import TS_S as TS
from tests.conftest import REPO

CFG = tomllib.loads((REPO / "hil.toml").read_text())
ALPHA = 0.889
DEFAULTS = FractionalSettings.from_config(CFG)
# MATH §6's band edge (300 rad/s) lags 8.5° at 50 rad/s; hil.toml's 1000 rad/s keeps it < 3°
WIDE = FractionalSettings(DEFAULTS.band_low_rad_s, 1000.0, DEFAULTS.order, 1000.0)


def errors(f: FractionalDerivative, w: np.ndarray) -> tuple[float, float]:
    """(max relative magnitude error, max phase error [deg]) against (jω)^α."""
    ratio = f.frequency_response(w) / (1j * w) ** f.alpha
    mag = np.max(np.abs(np.abs(ratio) - 1.0))
    return float(mag), float(np.max(np.abs(np.degrees(np.angle(ratio)))))


def test_matches_jw_alpha_within_5_percent_and_3_degrees_on_0p1_to_50_rad_s() -> None:
    assert DEFAULTS == WIDE, "the acceptance holds for the hil.toml defaults"
    f = FractionalDerivative.from_settings(ALPHA, TS, DEFAULTS)
    mag, ph = errors(f, np.logspace(-1, math.log10(50.0), 500))
    assert mag < 0.05
    assert ph < 3.0


def test_hil_toml_defaults_match_up_to_the_paper_crossover() -> None:
    f = FractionalDerivative.from_config(CFG, ALPHA, TS)
    mag, ph = errors(f, np.logspace(-1, math.log10(12.26), 300))
    assert mag < 0.05
    assert ph < 3.0


def test_zero_dc_gain_exactly() -> None:
    f = FractionalDerivative.from_config(CFG, ALPHA, TS)
    assert f.frequency_response(0.0) == 0.0
    f.reset_to(0.37)
    assert all(f.update(0.37) == 0.0 for _ in range(2000))


def test_step_response_creeps_like_t_pow_minus_alpha_and_returns_to_zero() -> None:
    f = FractionalDerivative.from_config(CFG, ALPHA, TS)
    n = int(600.0 / TS)
    y = np.fromiter((f.update(1.0) for _ in range(n)), float, n)
    creep = 1.0 ** -ALPHA / math.gamma(1.0 - ALPHA)  # MATH.md §6: e(t) ~ t^(−α)/Γ(1−α)
    assert y[int(1.0 / TS)] == pytest.approx(creep, rel=0.02)
    assert np.all(np.diff(y) <= 0.0)
    assert 0.0 <= y[-1] < 1e-6 * y[0]


def test_reset_to_avoids_the_initial_offset_kick() -> None:
    cold = FractionalDerivative.from_config(CFG, ALPHA, TS)
    warm = FractionalDerivative.from_config(CFG, ALPHA, TS)
    warm.reset_to(0.2)
    assert abs(cold.update(0.2)) > 1.0
    assert warm.update(0.2) == 0.0


def test_shift_memory_hides_an_input_jump() -> None:
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(0.0, 1e-3, 3000))
    ref = FractionalDerivative.from_config(CFG, ALPHA, TS)
    shifted = FractionalDerivative.from_config(CFG, ALPHA, TS)
    y_ref = [ref.update(v) for v in x]
    y_sh = [shifted.update(v) for v in x[:1500]]
    shifted.shift_memory(0.3)
    y_sh += [shifted.update(v + 0.3) for v in x[1500:]]
    assert np.max(np.abs(np.array(y_sh) - np.array(y_ref))) < 1e-9


def test_update_and_frequency_response_realise_the_same_filter() -> None:
    f = FractionalDerivative.from_settings(ALPHA, TS, WIDE)
    sos = f.full_sos
    x = np.random.default_rng(1).normal(size=4000)
    y = np.array([f.update(v) for v in x])
    assert np.max(np.abs(y - signal.sosfilt(sos, x))) < 1e-9 * np.max(np.abs(y))
    w = np.logspace(-2, 3, 50)
    _, h = signal.sosfreqz(sos, worN=w * TS)
    # near z = 1 each biquad's numerator and denominator are ~1e-8: evaluation rounding ~1e-8
    assert np.max(np.abs(f.frequency_response(w) / h - 1.0)) < 1e-6


def test_oustaloup_has_the_band_edge_gains() -> None:
    z, p, k = oustaloup_zpk(ALPHA - 1.0, 1e-2, 300.0, 5)
    assert len(z) == len(p) == 11
    assert k * np.prod(z / p) == pytest.approx(1e-2 ** (ALPHA - 1.0), rel=1e-12)
    assert k == pytest.approx(300.0 ** (ALPHA - 1.0), rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"alpha": 2.0}, "alpha"),
        ({"band_low_rad_s": 400.0}, "band_low_rad_s"),
        ({"order": 0}, "order"),
        ({"derivative_pole_rad_s": -1.0}, "derivative_pole_rad_s"),
    ],
)
def test_invalid_settings_name_the_argument(kwargs: dict, name: str) -> None:
    args = {"alpha": ALPHA, "ts_s": TS, "band_low_rad_s": 1e-2, "band_high_rad_s": 300.0,
            "order": 5, "derivative_pole_rad_s": 300.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        FractionalDerivative(**args)


@pytest.mark.parametrize("alpha", [0.89, 1.33])
def test_replay_and_added_responses_give_the_memory_of_the_other_history(alpha: float) -> None:
    """A filter replayed over a history, or one given the response to the difference of two
    histories, goes on exactly as one that was fed that history; peek leaves the memory as it
    is."""
    rng = np.random.default_rng(2)
    x, dx = rng.standard_normal(400).cumsum() * 1e-2, rng.standard_normal(400) * 1e-3
    future = rng.standard_normal(50) * 1e-2 + x[-1]

    def fed(history: np.ndarray) -> FractionalDerivative:
        d = FractionalDerivative(alpha, TS, 1e-2, 1e3, 4, 1e3)
        d.replay(history)
        return d

    truth, shifted = fed(x + dx), fed(x)
    shifted.add_response(dx)
    peeked = truth.peek(future[0] + dx[-1])
    outputs = [(truth.update(f + dx[-1]), shifted.update(f + dx[-1])) for f in future]
    assert peeked == outputs[0][0]
    assert np.allclose(*zip(*outputs, strict=True), rtol=1e-9, atol=1e-12)
