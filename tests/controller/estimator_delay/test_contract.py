"""The contract both delay estimators keep and the factory (controller/estimator_delay)."""

import tomllib

import numpy as np
import pytest

from controller.estimator_delay import (
    ExactDelayEstimator,
    PadeDelayEstimator,
    make_delay_estimator,
)
from controller.identify import IdentifySettings, identify
from tests.conftest import REPO
from tests.controller.estimator_delay.traces import GATE, TRUTHS, TS, load, replay


def test_no_estimate_before_motor_onset() -> None:
    t, ref, tm = load("nominal-noisefree")
    onset = TRUTHS["nominal-noisefree"]["onset_s"]
    for method in ("exact", "pade"):
        est = make_delay_estimator(method, TS, GATE)
        fits, _ = replay(est, t[t < onset], ref[t < onset], tm[t < onset])
        assert not any(e.valid for _tt, e in fits)  # the command has moved, the motor has not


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
    cfg = tomllib.loads((REPO / "hil.toml").read_text())
    t, ref, tm = load("nominal-noisefree")
    tm = tm + 2e-4 * np.random.default_rng(0).standard_normal(len(t))  # > the LSB allowance
    extra = {"onset_threshold_lsb": 3.5, "frequency_start": "onset", "input_hold": "foh"}
    for gate, locks in ((5e-2, True), (1e-4, False)):  # no fit passes a 0.01 % gate
        res = identify(t, ref, tm, np.zeros_like(t),
                       IdentifySettings.from_config(cfg, **extra, oe_max_rel_residual=gate))
        assert (res["tau"]["value"] is not None) == locks



@pytest.mark.parametrize("method", ["exact", "pade"])
def test_fit_job_then_apply_gives_what_fit_gives(method: str) -> None:
    """Both estimators take their fits as jobs (the supervisor never asks which one it has): the
    applied outcome is the estimate fit() gives on the same samples, with its duration."""
    t, ref, tm = load("nominal-noisefree")
    by_fit, by_job = make_delay_estimator(method, TS, GATE), make_delay_estimator(method, TS, GATE)
    for i in range(round(1.2 / TS)):
        by_fit.update(float(ref[i]), float(tm[i]))
        by_job.update(float(ref[i]), float(tm[i]))
    outcome = by_job.fit_job()()
    assert by_job.apply(outcome) == by_fit.fit() == outcome.estimate
    assert outcome.estimate.valid and outcome.excited
    assert outcome.duration_s == by_job.fit_durations_s[-1] > 0.0


@pytest.mark.parametrize("method", ["exact", "pade"])
def test_reset_takes_a_prior_mu_and_forgets_the_samples(method: str) -> None:
    t, ref, tm = load("nominal-noisefree")
    est = make_delay_estimator(method, TS, GATE)
    replay(est, t, ref, tm)
    assert est.excited and est.last.valid
    est.reset(mu0=0.05)
    assert not est.excited and not est.last.valid and est.fit_durations_s == []
    if isinstance(est, ExactDelayEstimator):
        assert est.mu0 == 0.05  # the grid search's μ (the Padé LS needs none)


def test_only_the_exact_fit_starts_from_stored_samples() -> None:
    assert ExactDelayEstimator.starts_from_history
    assert not PadeDelayEstimator.starts_from_history
    with pytest.raises(NotImplementedError, match="rest"):
        PadeDelayEstimator(TS, 1e13, GATE).start_from_history([0.0, 0.0], [0.0, 0.0], 2)
