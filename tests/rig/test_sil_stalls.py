"""SIL with the bus run's host stalls (``[sil]`` in hil.toml, rig.sim.HostStalls)."""

from __future__ import annotations

import numpy as np
import pytest

from rig import config, scenario
from rig.sim import HostStalls, simulate
from rig.simrun import evaluate
from tests.conftest import REPO

pytestmark = pytest.mark.timeout(300)


def test_stalls_hold_the_expected_share_of_ticks() -> None:
    stalls = HostStalls(rate_hz=20.0, mean_s=0.01, seed=3)
    held = np.array([stalls.holds(k) for k in range(200_000)])
    # a stall starts at rate·Ts per free tick and lasts 1 + floor(Exp(mean/Ts)) ticks
    p, length = 20.0 * 0.002, 1 + 1 / np.expm1(0.002 / 0.01)
    expected = p * length / (1 + p * length)
    assert held.mean() == pytest.approx(expected, rel=0.05)
    assert not any(HostStalls(0.0, 0.01, 3).holds(k) for k in range(10_000))


def nominal_with_stalls(extra: dict) -> dict:
    scen = scenario.load("paper-nominal")
    cfg = scen.config(config.load(REPO / "hil.toml"), {"sil.stall_rate_hz": 20.0, **extra})
    result = simulate(cfg, scen)
    return evaluate(result, scen, mode="hil")


def test_moves_stay_damped_under_host_stalls() -> None:
    """Stalls make prediction-error spikes; the 0.3 s error window does not take them for a
    plant change (with 0.1 s it did: Kd went to 0 and the next move overshot by ~56 %)."""
    metrics = nominal_with_stalls({})
    assert metrics["summary"]["moves.overshoot_pct_max"] <= 5.0
    assert metrics["summary"]["moves.settling_excess_s_max"] <= 1.2
    short = nominal_with_stalls({"supervisor.error_window_s": 0.1})
    assert short["summary"]["moves.overshoot_pct_max"] > 20.0, "the failure this guards against"
