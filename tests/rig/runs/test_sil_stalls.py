"""SIL with the bus run's host stalls (``[sil]`` in hil.toml, rig.runs.sil.HostStalls)."""

from __future__ import annotations

import numpy as np
import pytest

from rig import config, scenario
from rig.runs.evaluate import evaluate_sil
from rig.runs.sil import HostStalls, simulate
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


def nominal(extra: dict):
    scen = scenario.load("paper-nominal")
    cfg = scen.config(config.load(REPO / "hil.toml"), extra)
    result = simulate(cfg, scen)
    return result, evaluate_sil(result, scen, mode="hil")


def test_stalls_shorter_than_the_playout_lead_change_nothing() -> None:
    """Set points leave the link link.playout_lead_s (0.3 s) before they are due and the drive
    holds them till then: 20 stalls a second of 20 ms mean leave every tick as it was. Released
    at their due time (lead 0), the same stalls break the moves' overshoot bound (5 %)."""
    calm, _ = nominal({})
    stalled, _ = nominal({"sil.stall_rate_hz": 20.0, "sil.stall_mean_s": 0.02})
    applied = "theta_m_ref_applied_rad"
    assert np.array_equal(stalled.trace[applied], calm.trace[applied])
    assert np.array_equal(stalled.trace["theta_t_rad"], calm.trace["theta_t_rad"])
    _, unbuffered = nominal({"sil.stall_rate_hz": 20.0, "sil.stall_mean_s": 0.02,
                             "link.playout_lead_s": 0.0})
    assert unbuffered["summary"]["moves.overshoot_pct_max"] > 5.0, "what the lead prevents"


def test_moves_stay_damped_under_host_stalls_without_a_playout_lead() -> None:
    """Stalls make prediction-error spikes; at the 0.01 rad threshold the 0.3 s error window
    does not take them for a plant change. With 0.1 s it does, at rest: safe mode sets Kd to 0,
    and the next move, made before the relock, rings unless it has the pre-lock tuning (measured
    56 % without it, 2.4 % with it). The default threshold is lower (0.006) since the playout
    lead absorbs such stalls: without that lead, it needs the higher one."""
    unbuffered = {"sil.stall_rate_hz": 20.0, "link.playout_lead_s": 0.0,
                  "supervisor.error_threshold_rad": 0.01}
    _, metrics = nominal(unbuffered)
    assert metrics["summary"]["moves.overshoot_pct_max"] <= 5.0
    assert metrics["summary"]["moves.settling_excess_s_max"] <= 1.2
    short_window = {**unbuffered, "supervisor.error_window_s": 0.1}
    restarted, short = nominal(short_window)
    assert any(r["reason"] == "error" for r in restarted.restarts), "stalls taken for a change"
    assert short["summary"]["moves.overshoot_pct_max"] <= 5.0
    _, unprotected = nominal({**short_window, "tuning.prelock.enabled": False})
    assert unprotected["summary"]["moves.overshoot_pct_max"] > 20.0, "what the pre-lock prevents"
