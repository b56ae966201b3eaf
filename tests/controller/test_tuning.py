"""Eq. 32 tuning and the design analysis of the discretised loop (MATH.md §6, Fig. 8)."""

from __future__ import annotations

import cmath
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from controller.design_plot import plot_nyquist
from controller.fractional import FractionalDerivative, FractionalSettings
from controller.tuning import (
    TuningRule,
    closed_loop_roots,
    design,
    design_from_config,
    gains,
    least_damped_root,
    loop_response,
    nyquist,
)
from protocol.timing import TS_S as TS
from tests.conftest import REPO

CFG = tomllib.loads((REPO / "hil.toml").read_text())
W0 = 11.54
PAPER_WC = CFG["tuning"]["paper_crossover_rad_s"]
DEFAULTS = FractionalSettings.from_config(CFG)
# band edge 1000 rad/s (hil.toml): D^α lags 0.6° at 12.26 rad/s (MATH §6's 300 rad/s lags 2.0°)
WIDE = FractionalSettings(DEFAULTS.band_low_rad_s, 1000.0, DEFAULTS.order, 1000.0)


def test_eq32_paper_values_and_exact_continuous_margin() -> None:
    alpha, kd = gains(80.0, PAPER_WC, W0)
    assert alpha == pytest.approx(0.889, abs=0.001)
    assert kd == pytest.approx(0.0139, abs=0.0002)
    lw = kd * (1j * PAPER_WC) ** alpha * W0**2 / (W0**2 - PAPER_WC**2)
    assert abs(lw) == pytest.approx(1.0, rel=1e-12)
    assert math.degrees(cmath.phase(lw)) == pytest.approx(-100.0, abs=1e-9)


def test_eq32_rejects_crossover_at_or_below_omega_with_the_values() -> None:
    with pytest.raises(ValueError, match=r"crossover_rad_s = 12\.26.*omega_rad_s = 13\.0"):
        gains(80.0, 12.26, 13.0)


def test_rules_scaled_and_paper() -> None:
    scaled = TuningRule.from_config(CFG)
    assert scaled.rule == "scaled"
    assert scaled.crossover(W0) == pytest.approx(1.7 * W0)
    paper = TuningRule("paper", 80.0, 1.7, PAPER_WC)
    assert paper.gains(W0)[2] == PAPER_WC
    with pytest.raises(ValueError, match="crossover_rad_s"):
        paper.gains(13.0)  # lighter payload: w above the fixed ωc
    with pytest.raises(ValueError, match="rule"):
        TuningRule("fast", 80.0, 1.7, PAPER_WC)


def test_paper_design_margin_on_discretised_loop_and_light_damping() -> None:
    d = design(80.0, PAPER_WC, W0, TS, WIDE)
    assert d.alpha == pytest.approx(0.889, abs=0.001)
    assert d.kd == pytest.approx(0.0139, abs=0.0002)
    assert d.phase_margin_deg == pytest.approx(80.0, abs=1.0)
    assert d.crossover_rad_s == pytest.approx(PAPER_WC, abs=0.05)
    assert 0.05 <= d.damping <= 0.07
    assert d.pole == pytest.approx(complex(-0.699, 11.647), abs=0.01)  # MATH.md §6
    below = [c for c in d.crossings if c.omega_rad_s < W0]
    assert len(d.crossings) == 2 and len(below) == 1
    assert below[0].phase_deg == pytest.approx(80.0, abs=1.0)  # the harmless crossing


def test_300_rad_s_band_margin_deficit_is_the_filter_phase_error_at_crossover() -> None:
    narrow = {"band_low_rad_s": DEFAULTS.band_low_rad_s, "band_high_rad_s": 300.0,
              "order": DEFAULTS.order, "derivative_pole_rad_s": 300.0}
    cfg = {**CFG, "tuning": {**CFG["tuning"], "rule": "paper"}, "fractional": narrow}
    d = design_from_config(cfg, W0, ts_s=TS)
    f = FractionalDerivative.from_settings(d.alpha, TS, FractionalSettings(**narrow))
    wc = d.crossover_rad_s
    lag = math.degrees(cmath.phase(complex(f.frequency_response(wc) / (1j * wc) ** d.alpha)))
    assert d.phase_margin_deg == pytest.approx(80.0 + lag, abs=0.1)
    assert d.phase_margin_deg < 79.0  # 300 rad/s band edge: a 2° deficit, see MATH.md §6


def test_scaled_rule_is_well_damped() -> None:
    d = design_from_config(CFG, W0, ts_s=TS)
    assert d.crossover_rad_s == pytest.approx(1.7 * W0, rel=0.01)
    assert d.damping >= 0.5


def test_integer_order_damping_matches_the_second_order_formula() -> None:
    alpha, kd = gains(90.0, 20.0, W0)  # α = 1: s² + Kd w² s + w², ζ = Kd w/2
    assert alpha == 1.0
    _, zeta = least_damped_root(alpha, kd, W0)
    assert zeta == pytest.approx(kd * W0 / 2.0, rel=1e-9)


def test_roots_solve_the_characteristic_equation_on_the_principal_sheet() -> None:
    alpha, kd = gains(80.0, 1.7 * W0, W0)
    roots = closed_loop_roots(alpha, kd, W0)
    assert roots
    for s in roots:
        assert abs(cmath.phase(s)) < math.pi
        val = s * s + kd * W0**2 * cmath.exp(alpha * cmath.log(s)) + W0**2
        assert abs(val) < 1e-8 * W0**2


def test_motor_lag_reduces_the_margin_by_its_phase() -> None:
    d = design(80.0, PAPER_WC, W0, TS, WIDE, mu_s=0.03)
    lag = 2.0 * math.degrees(math.atan(0.03 * d.crossover_rad_s))
    assert d.phase_margin_deg == pytest.approx(80.0 - lag, abs=1.0)


def test_nyquist_data_and_plot(tmp_path: Path) -> None:
    d = design(80.0, PAPER_WC, W0, TS, WIDE)
    w, lw = nyquist(d)
    assert np.all(np.isfinite(lw))
    assert np.allclose(lw, loop_response(w, d.alpha, d.kd, W0, TS, WIDE))
    for c in d.crossings:
        lx = loop_response(np.array([c.omega_rad_s]), d.alpha, d.kd, W0, TS, WIDE)[0]
        assert abs(lx) == pytest.approx(1.0, abs=1e-9)
    out = plot_nyquist(d, tmp_path / "fig8.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
