"""Exact-delay output-error estimator (MATH.md §3, §9.5; controller/estimator_delay/exact.py)."""

import numpy as np
import pytest

from controller.estimator_delay import ExactDelayEstimator
from controller.sentinel import Sentinel
from tests.controller.estimator_delay.traces import (
    GATE,
    NOISE,
    TRUTHS,
    TS,
    first_valid,
    load,
    quintic,
    replay,
    respond,
    simulate_plant,
)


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


def test_bad_fit_is_rejected() -> None:
    t, ref, tm = load("nominal-noisefree")
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    fits, _ = replay(est, t, ref, -tm)  # wrong sign: no (τ, μ) explains it
    assert fits and not any(e.valid for _tt, e in fits)
    assert est.rel_residual > 0.05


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



def _from_history(cmd: np.ndarray, y: np.ndarray, min_contrast: float):
    """A fit from stored samples as after a trigger at 2 s, 0.6 s of data scored."""
    start = round(2.0 / TS)
    lo = start - round((1.5 + 0.25) / TS)
    est = ExactDelayEstimator(TS, 1.5, 0.03, GATE, "foh", noise_std_rad=NOISE)
    est.start_from_history(cmd[lo:start].tolist(), y[lo:start].tolist(), start - lo + 50,
                           max_rel_residual=0.45, min_contrast=min_contrast)
    for i in range(start, start + round(0.6 / TS)):
        est.update(float(cmd[i]), float(y[i]))
    return est.fit_job()()


def test_a_fit_from_stored_samples_of_a_periodic_motion_is_ambiguous() -> None:
    """At rest a mistuned loop rings: θm* is nearly periodic, and every delay that shifts it by
    a whole period fits θm alike. Such a fit is refused at the contrast gate, whatever the warm
    start; the same motion with a move in it (no longer periodic) passes and finds the delay."""
    t = np.arange(round(4.0 / TS)) * TS
    rng = np.random.default_rng(5)
    cmd = 0.02 * np.exp(0.1 * t) * np.sin(2.0 * np.pi * t / 0.3)  # period 0.3 s, growing
    stick_slip = 1e-3 * rng.standard_normal(len(t))  # what the delay model does not explain
    y = respond(cmd, 0.8, 0.03) + stick_slip
    ambiguous = _from_history(cmd, y, min_contrast=1.5)
    assert ambiguous.contrast < 1.2 and not ambiguous.estimate.valid
    unchecked = _from_history(cmd, y, min_contrast=0.0)
    assert unchecked.estimate.valid and unchecked.contrast == float("inf")  # the old behaviour
    moved = cmd + quintic(t, start=1.4, duration=0.3, amp=0.05)  # θm moves at 2.2 s
    clear = _from_history(moved, respond(moved, 0.8, 0.03) + stick_slip, min_contrast=1.5)
    assert clear.contrast > 3.0 and clear.estimate.valid
    assert abs(clear.estimate.tau - 0.8) < TS
