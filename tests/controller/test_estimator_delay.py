"""Delay estimators (MATH.md §3): corrected Padé form and the exact-delay output-error fit."""

import csv
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete, lsim

from controller.estimator_delay import (
    ExactDelayEstimator,
    PadeDelayEstimator,
    make_delay_estimator,
    motor_foh_filter,
)
from controller.identify import IdentifySettings, identify
from controller.sentinel import Sentinel

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
TRUTHS = json.loads((DATA / "truths.json").read_text())
TS = 0.002
LSB = 7e-5
GATE = 3.5 * LSB  # onset: |θm − θm(0)| above 3.5 encoder LSB
NOISE = LSB / math.sqrt(12.0)


def load(name: str) -> tuple[np.ndarray, ...]:
    with open(DATA / f"{name}.csv") as f:
        rows = list(csv.DictReader(f))
    return tuple(np.array([float(r[c]) for r in rows]) for c in ("t", "theta_ref", "theta_m"))


def quintic(t: np.ndarray, start: float = 0.2, duration: float = 0.4, amp: float = 0.5):
    s = np.clip((t - start) / duration, 0.0, 1.0)
    return amp * (10 * s**3 - 15 * s**4 + 6 * s**5)


def simulate_plant(tau: float, mu: float, hold: str, t_end: float = 2.0):
    """θm of M_μ e^(−τs) driven by the held quintic command, quantised to the encoder LSB."""
    t = np.arange(round(t_end / TS) + 1) * TS
    cmd = quintic(t)
    sub = 50
    tf = np.arange(len(t) * sub) * (TS / sub)
    if hold == "foh":
        u = np.interp(tf - tau, t, cmd, left=0.0)
    else:
        idx = np.clip(np.floor((tf - tau) / TS + 1e-9).astype(int), -1, len(t) - 1)
        u = np.where(idx >= 0, cmd[np.maximum(idx, 0)], 0.0)
    _tt, y, _x = lsim(([1.0], [mu * mu, 2 * mu, 1.0]), u, tf, interp=(hold == "foh"))
    return t, cmd, LSB * np.round(y[::sub] / LSB)


def replay(est, t, ref, tm, fit_every=4, sentinel=None):
    """Run a trace through an estimator; return [(t, estimate)] of the fits and the lock time."""
    fits, lock, last = [], None, None
    for i in range(len(t)):
        est.update(float(ref[i]), float(tm[i]))
        if i % fit_every == 0:
            last = est.fit()
            fits.append((t[i], last))
        if sentinel is not None and last is not None:
            if sentinel.update(last.tau, last.valid).converged:
                lock = t[i]
                break
    return fits, lock


def first_valid(fits):
    return next((tt, e) for tt, e in fits if e.valid)


def test_foh_motor_filter_matches_scipy() -> None:
    for mu in (0.002, 0.03, 0.2):
        b, a = motor_foh_filter(mu, TS)
        bd, ad, _ = cont2discrete(([1.0], [mu * mu, 2 * mu, 1.0]), TS, method="foh")
        assert np.allclose(b, np.ravel(bd)[-3:], rtol=1e-9, atol=1e-14)
        assert np.allclose(a, ad, rtol=1e-12)


def test_pade_is_exact_on_the_pade_plant() -> None:
    truth = TRUTHS["nominal-pade-plant"]
    t, ref, tm = load("nominal-pade-plant")
    est = PadeDelayEstimator(TS, 1e13, GATE)
    fits, lock = replay(est, t, ref, tm, fit_every=1, sentinel=Sentinel(0.2, 0.2, 1e-3, 2))
    late = [e for tt, e in fits if tt >= 0.4]  # from 0.2 s after the command
    assert late and all(e.valid for e in late)
    assert max(abs(e.tau / truth["tau"] - 1) for e in late) < 0.01
    assert max(abs(e.mu / truth["mu"] - 1) for e in late) < 0.01
    assert lock is not None


def test_pade_is_biased_on_a_true_dead_time() -> None:
    t, ref, tm = load("nominal-noisefree")
    fits, _ = replay(PadeDelayEstimator(TS, 1e13, GATE), t, ref, tm, fit_every=10)
    taus = [e.tau for tt, e in fits if tt >= 0.8 and e.valid]
    assert max(abs(x / 0.46 - 1) for x in taus) > 0.05  # MATH §3: never stays within 1 %


@pytest.mark.parametrize("name", ["nominal-noisefree", "nominal-noise1pct"])
def test_exact_delay_on_reference_trace(name: str) -> None:
    truth = TRUTHS[name]
    t, ref, tm = load(name)
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    fits, lock = replay(est, t, ref, tm, sentinel=Sentinel(0.2, 0.2, 1e-3, 2))
    t1, e1 = first_valid(fits)
    assert t1 - truth["onset_s"] <= 0.01  # the first fit after onset ...
    assert abs(e1.tau / truth["tau"] - 1) < 0.01  # ... is within 1 %
    assert lock is not None and lock - truth["onset_s"] < 0.3  # MATH §3: 0.25 s after onset
    assert abs(est.last.tau / truth["tau"] - 1) < 1e-3
    assert abs(est.last.mu / truth["mu"] - 1) < 1e-2
    assert len(est.fit_durations_s) == sum(1 for tt, _e in fits if tt >= truth["onset_s"])


@pytest.mark.parametrize(("tau", "mu"), [(0.4633, 0.025), (0.2871, 0.06)])
def test_exact_delay_on_own_fractional_true_delay_plant(tau: float, mu: float) -> None:
    t, cmd, tm = simulate_plant(tau, mu, "foh")
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    fits, lock = replay(est, t, cmd, tm, sentinel=Sentinel(0.2, 0.2, 1e-3, 2))
    _t1, e1 = first_valid(fits)
    assert abs(e1.tau / tau - 1) < 0.01
    assert lock is not None
    assert abs(est.last.tau - tau) < 0.05 * TS  # sub-sample delay resolved
    assert abs(est.last.mu / mu - 1) < 0.01


def test_zoh_actuator_half_sample_correction() -> None:
    tau = 0.37
    t, cmd, tm = simulate_plant(tau, 0.03, "zoh")
    zoh = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "zoh", noise_std_rad=NOISE)
    foh = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    replay(zoh, t, cmd, tm)
    replay(foh, t, cmd, tm)
    assert abs(zoh.last.tau - tau) < 0.1 * TS
    assert abs(foh.last.tau - (tau + TS / 2)) < 0.1 * TS


def test_no_estimate_before_motor_onset() -> None:
    t, ref, tm = load("nominal-noisefree")
    onset = TRUTHS["nominal-noisefree"]["onset_s"]
    for method in ("exact", "pade"):
        est = make_delay_estimator(method, TS, GATE)
        fits, _ = replay(est, t[t < onset], ref[t < onset], tm[t < onset])
        assert not any(e.valid for _tt, e in fits)  # the command has moved, the motor has not


def test_bad_fit_is_rejected() -> None:
    t, ref, tm = load("nominal-noisefree")
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    fits, _ = replay(est, t, ref, -tm)  # wrong sign: no (τ, μ) explains it
    assert fits and not any(e.valid for _tt, e in fits)
    assert est.rel_residual > 0.05


def test_factory_and_bad_names() -> None:
    assert isinstance(make_delay_estimator("exact", TS, GATE), ExactDelayEstimator)
    assert isinstance(make_delay_estimator("pade", TS, GATE), PadeDelayEstimator)
    with pytest.raises(ValueError, match="delay_method"):
        make_delay_estimator("smith", TS, GATE)
    with pytest.raises(ValueError, match="input_hold"):
        ExactDelayEstimator(TS, 1.5, 0.03, GATE, "trapezoid")


def test_factory_passes_the_residual_gate_and_identify_uses_it() -> None:
    est = make_delay_estimator("exact", TS, GATE, max_rel_residual=0.2)
    assert isinstance(est, ExactDelayEstimator) and est.max_rel_residual == 0.2
    cfg = tomllib.loads((Path(__file__).resolve().parents[2] / "hil.toml").read_text())
    t, ref, tm = load("nominal-noisefree")
    tm = tm + 2e-4 * np.random.default_rng(0).standard_normal(len(t))  # > the LSB allowance
    extra = {"onset_threshold_lsb": 3.5, "frequency_start": "onset", "input_hold": "foh"}
    for gate, locks in ((5e-2, True), (1e-4, False)):  # no fit passes a 0.01 % gate
        res = identify(t, ref, tm, np.zeros_like(t),
                       IdentifySettings.from_config(cfg, **extra, oe_max_rel_residual=gate))
        assert (res["tau"]["value"] is not None) == locks


def test_reset_clears_the_fit_durations() -> None:
    t, ref, tm = load("nominal-noisefree")
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    replay(est, t, ref, tm)
    assert est.fit_durations_s
    est.reset()
    assert est.fit_durations_s == []


def test_fit_job_works_on_a_snapshot() -> None:
    """The job of fit_job() sees the samples of the moment it was taken, whatever comes later;
    apply() installs its outcome exactly as fit() would."""
    t, ref, tm = load("nominal-noisefree")
    half = len(t) // 2
    a = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    b = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    for i in range(half):
        a.update(float(ref[i]), float(tm[i]))
        b.update(float(ref[i]), float(tm[i]))
    job = a.fit_job()
    for i in range(half, len(t)):
        a.update(float(ref[i]), float(tm[i]))  # the live estimator moves on
    late = a.apply(job())
    assert late == b.fit() and late.valid
    assert a.rel_residual == b.rel_residual and len(a.fit_durations_s) == 1


def respond(cmd: np.ndarray, tau: float, mu: float) -> np.ndarray:
    """θm of M_μ e^(−τs) driven by the FOH-interpolated cmd (at rest at cmd[0] before), on the
    encoder grid."""
    t = np.arange(len(cmd)) * TS
    sub = 20
    tf = np.arange(len(t) * sub) * (TS / sub)
    u = np.interp(tf - tau, t, cmd - cmd[0], left=0.0)
    _tt, y, _x = lsim(([1.0], [mu * mu, 2 * mu, 1.0]), u, tf)
    return LSB * np.round((y[::sub] + cmd[0]) / LSB)


@pytest.mark.parametrize(("tau", "mu"), [(0.562, 0.03), (0.802, 0.025)])
def test_fit_from_stored_history_needs_no_rest(tau: float, mu: float) -> None:
    """MATH.md §9.5: started mid-motion from stored samples (input history before the scored
    ones, free offset), the fit still finds the exact delay, and scores the model in use too."""
    t = np.arange(round(4.0 / TS)) * TS
    rng = np.random.default_rng(3)
    cmd = (0.3 + 0.1 * np.sin(2.0 * np.pi * 0.7 * t) + quintic(t, start=1.0, duration=1.5)
           + 5e-3 * rng.standard_normal(len(t)))  # never at rest
    y = respond(cmd, tau, mu)
    start = round(2.0 / TS)  # the trigger, mid-motion
    lo = start - round((1.5 + 0.25) / TS)
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    est.start_from_history(cmd[lo:start].tolist(), y[lo:start].tolist(), start - lo + 50,
                           reference=(0.4, 0.03))
    for i in range(start, start + round(0.6 / TS)):
        est.update(float(cmd[i]), float(y[i]))
    out = est.fit_job()()
    assert out.estimate.valid and abs(out.estimate.tau - tau) < 0.1 * TS
    assert abs(out.estimate.mu / mu - 1) < 0.01
    assert out.reference_rel > 10 * out.rel_residual  # τ* = 0.4 s is rejected by the data
    assert est.fit_durations_s == []  # fit_job() alone installs nothing
