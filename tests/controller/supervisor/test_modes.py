"""Safe mode as a state machine and the Kd it sets at a retune (MATH.md §9.5;
controller/supervisor/modes.py, retune.py)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import pytest

from controller.supervisor import SupervisorSettings, Trust
from controller.supervisor.modes import ModelTrust
from controller.supervisor.retune import Retuner
from tests.controller.sil import TS, load_cfg


def test_an_error_trigger_in_motion_keeps_the_model_trusted() -> None:
    trust = ModelTrust()
    trust.error_trigger(at_rest=False)
    assert trust.mode is Trust.NORMAL and not trust.safe


def test_safe_mode_ends_at_the_tau_lock_if_omega_locked_since_the_trigger() -> None:
    trust = ModelTrust()
    trust.error_trigger(at_rest=True)
    assert trust.mode is Trust.SAFE and trust.safe
    trust.omega_lock(tau_locked=False)
    assert trust.safe  # ŵ alone does not end it
    trust.tau_lock()
    assert trust.mode is Trust.NORMAL


def test_safe_mode_waits_for_omega_after_a_tau_lock() -> None:
    trust = ModelTrust()
    trust.error_trigger(at_rest=True)
    trust.mode = Trust.PROVISIONAL
    trust.tau_lock()
    assert trust.mode is Trust.PROVISIONAL  # ŵ not locked since the trigger
    trust.omega_lock(tau_locked=True)
    assert trust.mode is Trust.NORMAL


@dataclass
class Params:
    omega_rad_s: float = 11.5
    tau_s: float = 0.5
    mu_s: float = 0.03
    k_nm_per_rad: float = 1.66
    alpha: float = 0.9
    kd: float = 0.1
    filter_tf_s: float = 0.1
    filter_order: int = 2


class FakePredictor:
    """Records the retunes; refuses delays above max_delay_s as SmithPredictor does."""

    def __init__(self, max_delay_s: float = 1.5) -> None:
        self.params = self.requested = Params()
        self.prediction_error = 0.0
        self.max_delay_s = max_delay_s
        self.calls: list[tuple[float, ...]] = []

    def retune(self, omega: float, tau: float, mu: float, kd: float, alpha: float,
               k: float | None = None, tf: float | None = None,
               order: int | None = None, reference: tuple[float, float] | None = None) -> None:
        if tau > self.max_delay_s:
            raise ValueError("tau out of range")
        self.calls.append((omega, tau, mu, kd, alpha, k, tf, order, reference))


@pytest.fixture(scope="module")
def settings() -> SupervisorSettings:
    cfg = load_cfg(supervisor__error_kd_factor=0.1, supervisor__error_provisional_kd_factor=0.5)
    return SupervisorSettings.from_config(cfg, TS)


def test_kd_follows_the_trust_mode(settings: SupervisorSettings) -> None:
    smith = FakePredictor()
    retuner = Retuner(smith, settings)
    alpha, kd, tf, order, reference = settings.tuning.gains(11.0, identified=True)
    assert reference is None  # the performance tuning's set point goes through its feedback
    for trust, factor in ((Trust.NORMAL, 1.0), (Trust.SAFE, 0.1), (Trust.PROVISIONAL, 0.5)):
        assert retuner.retune(trust, True, omega=11.0, k=1.7) == 11.0
        assert smith.calls[-1] == (11.0, 0.5, 0.03, pytest.approx(factor * kd), alpha, 1.7, tf,
                                   order, None)
    assert retuner.retune(Trust.NORMAL, True, tau=0.56, mu=0.028) == 11.5  # ŵ as in use
    assert smith.calls[-1][:3] == (11.5, 0.56, 0.028) and retuner.errors == 0


def test_a_refused_retune_keeps_the_model_and_counts(settings: SupervisorSettings) -> None:
    smith = FakePredictor(max_delay_s=1.0)
    retuner = Retuner(smith, settings)
    assert retuner.retune(Trust.NORMAL, True, tau=1.2) is None
    assert smith.calls == [] and retuner.errors == 1


def test_nothing_is_retuned_without_adaptation(settings: SupervisorSettings) -> None:
    smith = FakePredictor()
    retuner = Retuner(smith, replace(settings, adaptive=False))
    assert retuner.retune(Trust.NORMAL, True, omega=11.0) is None
    assert smith.calls == []
