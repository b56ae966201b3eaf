"""Prediction-error detector: notch and high-pass filter, threshold, arming and hold-off
(MATH.md §7, §9.5; controller/supervisor/error_detector.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.supervisor import ErrorDetector, ErrorFilter

TS = 0.002
HOLDOFF = 5  # ticks


def detector(threshold_rad: float = 0.01, enabled: bool = True) -> ErrorDetector:
    return ErrorDetector(ErrorFilter(TS, 11.52, 5.0, 1.0, 0.1), threshold_rad, HOLDOFF, enabled)


def test_filter_removes_the_model_mode_and_the_offset() -> None:
    w = 9.11
    det = ErrorFilter(TS, w, 5.0, 1.0, 0.1)
    t = np.arange(round(20.0 / TS)) * TS
    ms = [det.update(0.13 * math.sin(w * x + 0.3) - 0.03) for x in t]
    assert math.sqrt(ms[-1]) < 2e-4  # 0.13 rad at w* and −χ/k̂ are gone
    det = ErrorFilter(TS, 11.52, 5.0, 1.0, 0.1)  # the plant at 9.11 while the model is 11.52
    ms = [det.update(0.05 * math.sin(w * x)) for x in t]
    assert math.sqrt(ms[-1]) > 0.02


def test_armed_from_the_holdoff_on_when_enabled_and_idle() -> None:
    det = detector()
    assert [det.armed(k, idle=True) for k in range(HOLDOFF + 2)] == [False] * HOLDOFF + [True] * 2
    assert not det.armed(HOLDOFF, idle=False)  # identifying or in safe mode
    assert not detector(enabled=False).armed(HOLDOFF, idle=True)


def test_hold_off_restarts_the_wait_and_an_open_loop_never_shortens_it() -> None:
    det = detector()
    det.hold_off(100)  # a restart or a retune at tick 100
    assert not det.armed(100 + HOLDOFF - 1, True) and det.armed(100 + HOLDOFF, True)
    det.open_loop(102)
    assert not det.armed(102 + HOLDOFF - 1, True) and det.armed(102 + HOLDOFF, True)
    det.hold_off(200)
    det.open_loop(199)  # the earlier open loop ends before: the longer wait stands
    assert not det.armed(200 + HOLDOFF - 1, True) and det.armed(200 + HOLDOFF, True)


def test_a_large_error_calls_for_a_restart_only_once_armed() -> None:
    holdoff = 400
    det = ErrorDetector(ErrorFilter(TS, 11.52, 5.0, 1.0, 0.1), 0.01, holdoff)
    assert not det.update(math.nan)  # before the predictor's first step: ignored
    assert det.rms == 0.0
    above = [det.update(0.2 * math.sin(2.0 * math.pi * 3.0 * k * TS)) for k in range(1, 600)]
    fired = [a and det.armed(k, idle=True) for k, a in enumerate(above, start=1)]
    assert any(above[: holdoff - 1]) and det.rms > 0.01  # large before the hold-off ended ...
    assert fired.index(True) + 1 == holdoff  # ... but a restart comes at its end
    assert all(fired[holdoff - 1:])  # and at every armed tick while it stays large


def test_a_small_error_never_calls_for_a_restart() -> None:
    det = detector(threshold_rad=0.01)
    rng = np.random.default_rng(1)
    assert not any(det.update(1e-3 * float(x)) for x in rng.standard_normal(5000))
    assert 0.0 < det.rms < 0.01


def test_the_low_pass_keeps_the_gauge_noise_below_the_threshold() -> None:
    """σ/k̂ = 9 mrad of white noise (σ = 0.015 N·m) is above the 6 mrad threshold: the 50 rad/s
    low-pass leaves √(a/(2 − a)) = 0.22 of it, and passes a change at the link's frequencies."""
    noise = 0.009 * np.random.default_rng(7).standard_normal(round(10.0 / TS))
    plain, low = ErrorFilter(TS, 11.52, 5.0, 1.0, 0.3), ErrorFilter(TS, 11.52, 5.0, 1.0, 0.3, 50.0)
    rms = [math.sqrt(np.mean([f.update(x) for x in noise][round(2.0 / TS):])) for f in (plain, low)]
    a = 1.0 - math.exp(-50.0 * TS)
    assert rms[0] > 0.006 and rms[1] == pytest.approx(0.009 * math.sqrt(a / (2.0 - a)), rel=0.1)
    t = np.arange(round(10.0 / TS)) * TS
    low = ErrorFilter(TS, 11.52, 5.0, 1.0, 0.3, 50.0)
    ms = [low.update(0.05 * math.sin(9.11 * x)) for x in t]  # the plant at 9.11, the model 11.52
    assert math.sqrt(ms[-1]) > 0.02
