"""Gauge noise in the motor set point: its estimate and F's roll-off (controller/noise.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.noise import GaugeNoise, NoiseBudget
from controller.smith import SmithPredictor
from protocol.timing import TS_S as TS
from tests.controller.sil import load_cfg

CFG = load_cfg()
PERFORMANCE = load_cfg(tuning__prelock__enabled=False)
BUDGET = CFG["smith"]["output_noise_max_rad"]
TRUTH = {"omega": 11.536, "tau": 0.462, "mu": 0.03, "k": 1.637}  # locked at the nominal plant


def estimate(gauge: np.ndarray, average_s: float = 1.0) -> list[float]:
    """σ̂ [N·m] after each sample of ``gauge``."""
    est = GaugeNoise(TS, average_s)
    out = []
    for g in gauge:
        est.update(float(g))
        out.append(est.std_nm)
    return out


def test_gauge_noise_reads_white_noise_through_offset_drift_and_link_torque() -> None:
    t = np.arange(round(3.0 / TS)) * TS
    noise = 0.015 * np.random.default_rng(3).standard_normal(t.size)
    alone = estimate(noise)
    seen = estimate(noise + 0.05 + 0.005 * t + 0.2 * np.sin(11.5 * t))
    assert all(math.isnan(x) for x in seen[:round(1.0 / TS)])  # not before average_s
    assert seen[-1] == pytest.approx(alone[-1], rel=0.01)  # the signal leaves it as it is
    assert seen[-1] == pytest.approx(0.015, rel=0.1)  # ±4 % rms scatter over a 1 s average


def test_gauge_noise_does_not_difference_across_a_gap() -> None:
    est = GaugeNoise(TS, 0.01)
    for _ in range(20):
        est.update(0.0)
    est.gap()
    for _ in range(3):
        est.update(1.0)  # a jump across the gap: no difference spans it
    assert est.std_nm == 0.0


def noisy_set_point(sigma_nm: float, budget: bool) -> tuple[float, float]:
    """(rms of θm* [rad], F's pole [rad/s]) with θm still and white gauge noise σ, after a
    retune to the nominal truth 1 s in (open loop: what the gauge noise alone puts in θm*), with
    the performance tuning (biproper F)."""
    sp = SmithPredictor.from_config(PERFORMANCE)
    if not budget:
        sp.noise_budget = sp.gauge_noise = None
    rng = np.random.default_rng(5)
    u = []
    for k in range(round(3.0 / TS)):
        if k == round(1.2 / TS):
            p = sp.params
            sp.retune(TRUTH["omega"], TRUTH["tau"], TRUTH["mu"], p.kd, p.alpha, k=TRUTH["k"])
        u.append(sp.step(0.0, 0.0, 0.05 + sigma_nm * rng.standard_normal()))
    return float(np.std(u[round(1.5 / TS):])), sp.filter_rolloff_rad_s


def test_f_rolls_off_so_that_the_gauge_noise_stays_within_the_budget() -> None:
    rms_free, pole_free = noisy_set_point(0.015, budget=False)
    rms, pole = noisy_set_point(0.015, budget=True)
    print(f"\nθm* rms {rms_free:.3f} rad biproper F, {rms:.3f} rad with the pole at {pole:.0f}")
    assert pole_free == 0.0 and rms_free > 3.0 * BUDGET  # 0.2 rad: the drive faults
    assert CFG["smith"]["filter_rolloff_min_rad_s"] < pole < 1000.0
    assert rms == pytest.approx(BUDGET, rel=0.15)


def test_f_stays_biproper_within_the_budget() -> None:
    rms, pole = noisy_set_point(0.001, budget=True)  # paper-nominal's noise: 14 mrad
    assert pole == 0.0 and rms < BUDGET


def test_the_pole_never_goes_below_the_floor() -> None:
    sp = SmithPredictor.from_config(CFG)
    budget = NoiseBudget(1e-4, 50.0, 1.0)
    p = sp.params
    model = (p.kd, TRUTH["k"], TRUTH["omega"], TRUTH["tau"], p.filter_tf_s, p.filter_order)
    assert budget.rolloff(0.015, sp._dalpha, *model) == 50.0
    assert budget.rolloff(math.nan, sp._dalpha, *model) == 0.0  # σ̂ not known yet
