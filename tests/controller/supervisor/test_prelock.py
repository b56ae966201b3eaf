"""The pre-lock tuning (docs/prelock.md; controller/tuning.py Tunings, controller/supervisor/):
in force from the start until both ω and τ have locked, then the performance tuning, and again
after an error restart until both relock. Cheap: the locks are handed to the supervisor."""

from __future__ import annotations

import math

import pytest

from controller.core import ControllerCore
from controller.supervisor.modes import ModelTrust, Trust
from controller.supervisor.retune import Retuner
from tests.controller.sil import TS, load_cfg, move_metrics, ptp, scenario, simulate

R_MOVING = 0.1  # a reference away from the first one: a maneuver, r not at rest [rad]
NAN = math.nan


def build(**overrides: object) -> ControllerCore:
    """A controller of hil.toml (with overrides), stepped into a maneuver at rest sensors."""
    core = ControllerCore.from_config(load_cfg(**overrides), TS)
    core.step(0.0, 0.0, 0.05)
    core.step(R_MOVING, 0.0, 0.05)
    return core


def in_use(core: ControllerCore) -> tuple[float, ...]:
    """(α, Kd, Tf [s], F's order, reference model's α and Kd or nan) of the predictor after the
    pending retune is applied (one more tick)."""
    core.step(R_MOVING, 0.0, 0.05)
    p = core.smith.params
    return p.alpha, p.kd, p.filter_tf_s, p.filter_order, *(p.reference or (NAN, NAN))


def gains(core: ControllerCore, omega: float, identified: bool) -> object:
    """The tunings' gains as :func:`in_use` gives them, for pytest.approx (nan equal to nan)."""
    g = core.supervisor.settings.tuning.gains(omega, identified)
    return pytest.approx((*g[:4], *(g.reference or (NAN, NAN))), nan_ok=True)


def test_identified_needs_both_locks_since_the_last_error_trigger() -> None:
    trust = ModelTrust()
    assert not trust.identified and not trust.identified_with("tau")
    trust.applied("tau")
    assert not trust.identified and trust.identified_with("omega")
    trust.applied("omega")
    assert trust.identified
    trust.error_trigger(at_rest=False)
    assert not trust.identified and not trust.identified_with("omega")


def test_prelock_until_both_locks_then_performance_and_again_after_an_error_restart() -> None:
    core = build()
    sup = core.supervisor
    w0 = core.smith.params.omega_rad_s
    prelock = gains(core, w0, identified=False)
    assert in_use(core) == prelock != gains(core, w0, identified=True)
    assert core.smith.params.reference is not None  # the set point's reference model
    sup._lock_tau(0.462, 0.03)
    assert in_use(core) == prelock and core.smith.params.tau_s == 0.462
    sup._lock_omega(11.52, 1.66)
    assert in_use(core) == gains(core, 11.52, identified=True)
    assert core.smith.params.reference is None
    sup._restart_error()  # in motion: the model is kept, its tuning is the pre-lock one again
    assert in_use(core) == gains(core, 11.52, identified=False)
    assert (core.smith.params.omega_rad_s, core.smith.params.tau_s) == (11.52, 0.462)
    sup._lock_omega(11.6, 1.66)
    assert in_use(core) == gains(core, 11.6, identified=False)
    sup._lock_tau(0.47, 0.03)
    assert in_use(core) == gains(core, 11.6, identified=True)


def test_safe_mode_after_an_error_trigger_at_rest_detunes_the_performance_tuning() -> None:
    core = build()
    settings = core.supervisor.settings
    w0 = core.smith.params.omega_rad_s
    retuner = Retuner(core.smith, settings)
    assert retuner.retune(Trust.SAFE, identified=False) == w0
    alpha, kd, tf, order, _ = settings.tuning.gains(w0, identified=True)
    assert in_use(core) == pytest.approx(
        (alpha, kd * settings.policy.error_kd_factor, tf, order, NAN, NAN), nan_ok=True)


def test_without_prelock_tuning_the_performance_tuning_is_in_force_from_the_start() -> None:
    core = build(tuning__prelock__enabled=False)
    tunings = core.supervisor.settings.tuning
    w0 = core.smith.params.omega_rad_s
    assert tunings.prelock is None
    assert in_use(core) == gains(core, w0, identified=True)
    core.supervisor._lock_tau(0.462, 0.03)
    assert in_use(core) == gains(core, w0, identified=True)


def test_without_adaptation_the_prelock_tuning_stays() -> None:
    core = build(smith__adaptive=False)
    w0 = core.smith.params.omega_rad_s
    core.supervisor._lock_tau(0.462, 0.03)
    core.supervisor._lock_omega(11.52, 1.66)
    assert in_use(core) == gains(core, w0, identified=False)
    assert core.smith.params.tau_s == load_cfg()["smith"]["tau0_s"]


# ------------------------------------------------------------------------------ in SIL

@pytest.mark.parametrize("prelock", [True, False])
def test_a_10_pct_delay_prior_without_adaptation_stays_within_bounds_with_the_prelock_tuning(
        prelock: bool) -> None:
    """τ0 = 0.508 s, 10 % above the round trip (0.462 s), adaptation off: with the pre-lock
    tuning a 0.5 rad move overshoots ≤ 30 % (measured 20 %) and the tip's ripple 4–6 s after it
    is ≤ 10 mrad (5.8); with the performance tuning instead the loop is unstable (114 %, 0.86 rad
    ripple)."""
    sc = scenario(((0.5, 0.5),), 6.5, smith__adaptive=False, smith__tau0_s=0.508,
                  tuning__prelock__enabled=prelock)
    run = simulate(load_cfg(), sc)
    overshoot = move_metrics(run)[0].overshoot
    ripple = ptp(run, 4.5, 6.5)
    if prelock:
        assert overshoot <= 0.30 and ripple <= 0.010, (overshoot, ripple)
    else:
        assert overshoot > 0.30 or ripple > 0.010, (overshoot, ripple)


def test_two_locks_in_one_tick_both_reach_the_predictor() -> None:
    """ω and τ may lock in the same tick (without gauge noise they do, at 1.844 s): the second
    retune builds on the first one, still pending, not on the model in use (which dropped τ̂ and
    left paper-nominal's first move ringing at 36 %)."""
    core = build()
    core.supervisor._lock_tau(0.462, 0.03)
    core.supervisor._lock_omega(11.52, 1.66)
    in_use(core)
    p = core.smith.params
    assert (p.tau_s, p.omega_rad_s) == (0.462, 11.52)
    assert in_use(core) == gains(core, 11.52, identified=True)
