"""Rest of the reference and of the plant signals, motion onset and lock deadline (MATH.md §9.4,
§9.5; controller/supervisor/rest.py)."""

from __future__ import annotations

import pytest

from controller.supervisor import ManeuverDetector, RestTracker
from controller.supervisor.error_detector import ewma_gain
from controller.supervisor.rest import MotionOnset

TS = 0.002
REST_S = 0.1  # 50 ticks
DEADBAND = 1e-6
MIN_MOVE = 0.03


# ------------------------------------------------------------------------------ rest tracker


def test_rest_means_follow_a_first_order_lowpass() -> None:
    rest = RestTracker(TS, 0.5)
    rest.update(0.0, 0.1, 0.05, frozen=True)  # the first sample starts the means, even frozen
    assert (rest.u_rad, rest.theta_m_rad, rest.gauge_nm) == (0.0, 0.1, 0.05)
    n, a = 250, ewma_gain(0.5, TS)
    for _ in range(n):
        rest.update(1.0, 0.1, 0.25, frozen=False)
    assert rest.u_rad == pytest.approx(1.0 - (1.0 - a) ** n, rel=1e-12)
    assert rest.gauge_nm == pytest.approx(0.05 + 0.2 * (1.0 - (1.0 - a) ** n), rel=1e-12)
    assert rest.theta_m_rad == pytest.approx(0.1) and rest.jitter_rms == 0.0


def test_rest_means_are_frozen_while_identifying() -> None:
    rest = RestTracker(TS, 0.5)
    rest.update(0.0, 0.0, 0.0, frozen=False)
    rest.update(0.5, 0.2, 0.3, frozen=True)
    assert (rest.u_rad, rest.theta_m_rad, rest.gauge_nm, rest.jitter_rms) == (0.0,) * 4


def test_jitter_rms_is_that_of_theta_m_about_its_mean() -> None:
    rest = RestTracker(TS, 0.5)
    lsb = 7e-5
    for k in range(5000):  # ±2 LSB about 1 rad
        rest.update(0.0, 1.0 + (2 * lsb if k % 2 else -2 * lsb), 0.0, frozen=False)
    assert rest.theta_m_rad == pytest.approx(1.0, abs=lsb / 100)
    assert rest.jitter_rms == pytest.approx(2 * lsb, rel=0.02)


# ------------------------------------------------------------------------------ maneuvers


def maneuvers(refs: list[float]) -> list[bool]:
    det = ManeuverDetector(TS, REST_S, DEADBAND, MIN_MOVE)
    return [det.update(r) for r in refs]


def test_a_move_after_a_rest_starts_a_maneuver_once() -> None:
    ramp = [1e-3 * k for k in range(1, 40)]
    got = maneuvers([0.0] * 60 + ramp)
    assert got.index(True) == 60 and sum(got) == 1  # r keeps moving: one maneuver


def test_the_first_reference_is_the_anchor_not_a_move() -> None:
    assert not any(maneuvers([0.5] * 10))


def test_a_move_needs_the_rest_before_it() -> None:
    moves = [0.0] * 60 + [0.1] + [0.1] * 30 + [0.2] + [0.2] * 50 + [0.3]
    got = maneuvers(moves)
    assert [k for k, m in enumerate(got) if m] == [60, 142]  # not after a 30-tick rest
    jitter = [0.0] * 60 + [0.5e-6 * (-1) ** k for k in range(10)] + [0.1]  # inside the deadband
    assert maneuvers(jitter)[-1]


def test_rest_counts_only_after_the_reference_stops() -> None:
    det = ManeuverDetector(TS, REST_S, DEADBAND, MIN_MOVE)
    det.update(0.0)
    assert det.at_rest  # at rest since −∞ before the first tick
    det.update(0.1)
    assert not det.at_rest
    for _ in range(round(REST_S / TS)):
        det.update(0.1)
    assert det.at_rest


def test_taking_over_a_stand_in_reference() -> None:
    det = ManeuverDetector(TS, REST_S, DEADBAND, MIN_MOVE)
    det.update(0.0)
    det.take_over(0.01)  # a few mrad from the hold: re-anchored, not a maneuver
    assert not det.update(0.01)
    det.take_over(0.2)  # a move: the next tick starts a maneuver
    assert det.update(0.2)


# ------------------------------------------------------------------------------ onset


def rest_with_jitter(rms: float) -> RestTracker:
    rest = RestTracker(TS, 0.5)
    rest.theta_m_rad, rest.theta_m_var = 0.5, rms * rms
    return rest


def test_onset_threshold_is_the_larger_of_the_lsb_gate_and_the_jitter() -> None:
    onset = MotionOnset(2.5e-4, 6.0, 100, 300)
    onset.restart(10, rest_with_jitter(1e-5))
    assert onset.threshold_rad == 2.5e-4
    onset.restart(10, rest_with_jitter(1e-4))
    assert onset.threshold_rad == pytest.approx(6e-4)


def test_onset_is_found_once_from_the_rest_mean() -> None:
    onset = MotionOnset(2.5e-4, 6.0, 100, 300)
    onset.restart(10, rest_with_jitter(0.0))
    got = [onset.update(k, 0.5 + (k - 10) * 1e-4) for k in range(10, 20)]
    assert got.index(True) == 3 and sum(got) == 1 and onset.tick == 13  # 3e-4 > 2.5e-4
    assert onset.restart_tick == 10


def test_locks_are_late_after_the_timeout_from_onset_or_from_the_restart() -> None:
    onset = MotionOnset(2.5e-4, 6.0, 100, 300)
    onset.restart(0, rest_with_jitter(0.0))
    assert not onset.late(299) and onset.late(300)  # no onset: τ_max more to wait
    onset.update(50, 1.0)
    assert not onset.late(149) and onset.late(150)
