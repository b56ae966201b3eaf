"""SIL on a jittery, lossy link (rig.link.simlink in rig.runs.sil): the frames the link loses are
missed, the round trip grows by the jitter, and the controller copes as on the bus: it fills the
missed ticks, identifies the longer round trip and still the plant's frequency."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rig import config, scenario
from rig.runs.evaluate import evaluate_sil
from rig.runs.sil import simulate
from tests.conftest import REPO

ONE_MOVE = REPO / "tests" / "controllers" / "one-move.toml"  # paper-nominal's first move
ROUND_TRIP_S = 0.462  # forward 0.46 s + return 0 + one tick
JITTER_S, LOSS = 0.01, 0.05
pytestmark = pytest.mark.timeout(300)


def first_move(overrides: dict):
    """SIL of paper-nominal's first move (its identification) and 3 s of rest."""
    scen = dataclasses.replace(scenario.load(str(ONE_MOVE)), duration_s=5.0)
    result = simulate(scen.config(config.load(REPO / "hil.toml"), overrides), scen)
    return result, evaluate_sil(result, scen)


def first_lock(metrics: dict, name: str) -> dict:
    return metrics["estimates"][name][0]


def test_sil_loses_and_delays_what_the_link_does_and_the_controller_copes() -> None:
    clean, clean_metrics = first_move({})
    rough, metrics = first_move({"link.jitter_s": JITTER_S, "link.loss": LOSS})
    ticks = len(rough.trace["t_s"])
    assert clean.link["filled_ticks"] == clean.link["forward_lost"] == 0
    assert clean.link["round_trip_p50_s"] == clean.link["round_trip_max_s"] == \
        pytest.approx(ROUND_TRIP_S)
    # a tick's sensors are missed when its ENCODER or its GAUGE is lost
    assert rough.link["filled_ticks"] == pytest.approx((1 - (1 - LOSS) ** 2) * ticks, rel=0.2)
    assert rough.link["forward_lost"] == pytest.approx(LOSS * ticks, rel=0.3)
    # each direction adds up to its jitter: the later of the frames sent before, order kept
    extra = rough.link["round_trip_p50_s"] - ROUND_TRIP_S
    assert JITTER_S / 2 < extra < 2 * JITTER_S
    assert not np.array_equal(rough.trace["theta_m_ref_applied_rad"],
                              clean.trace["theta_m_ref_applied_rad"])
    tau, tau_clean = first_lock(metrics, "tau")["value"], first_lock(clean_metrics, "tau")["value"]
    print(f"\nround trip +{extra * 1e3:.1f} ms; τ lock {tau_clean:.4f} -> {tau:.4f} s; "
          f"{rough.link['filled_ticks']} ticks filled; ω error "
          f"{first_lock(metrics, 'omega')['error_pct']:.3f} %; overshoot "
          f"{metrics['moves'][0]['overshoot_pct']:.2f} %")
    assert JITTER_S / 2 < tau - tau_clean < 2 * JITTER_S
    assert abs(first_lock(metrics, "omega")["error_pct"]) < 0.3
    assert metrics["moves"][0]["overshoot_pct"] < 5.0


def test_the_drive_and_the_trace_see_the_plants_motor_angle_not_the_sensors_that_arrived() -> None:
    result, _ = first_move({"link.return_delay_s": 0.01})
    theta_m, encoder = result.trace["theta_m_rad"], result.trace["encoder_rad"]
    lsb = result.cfg["encoder"]["lsb_rad"]
    moving = np.abs(np.diff(theta_m)) > 10 * lsb
    assert moving.sum() > 100
    assert np.count_nonzero(theta_m != encoder) > len(theta_m) // 2, "the encoder is quantised"
    behind = np.abs(theta_m[5:] - encoder[5:]) > 2 * lsb  # the encoder arrives 5 ticks late
    assert behind[moving[4:]].all()
