"""The drive's safety envelope (emulator.drive, DESIGN §3) on plain numbers: implausible set points
are dropped and counted, a run of them or a following error faults the drive, which holds."""

from __future__ import annotations

import pytest

from emulator.drive import BAD_COMMAND, ENABLED, FAULT, FOLLOWING_ERROR, Drive
from protocol.timing import TS_S
from rig import config

CFG = config.load()
RUN = CFG["drive"]["implausible_fault_count"]
MAX_STEP = CFG["drive"]["rate_limit_rad_s"] * TS_S


def enabled_drive() -> Drive:
    drive = Drive.from_config(CFG, TS_S)
    drive.command(0.0, 0.0, enable=True, fault_reset=False, theta_m_rad=0.0)
    assert drive.state == ENABLED
    return drive


def test_a_jump_of_3_rad_in_one_tick_is_dropped_and_counted() -> None:
    drive = enabled_drive()
    assert drive.plausible(0, 0.0, 0.0)
    assert not drive.plausible(1, 3.0, 0.0)
    assert drive.envelope.implausible == 1 and drive.state == ENABLED
    assert drive.plausible(2, 0.0, 0.0), "the next sane one is taken"


def test_the_rate_limit_scales_with_the_ticks_between_due_times() -> None:
    drive = enabled_drive()
    assert drive.plausible(0, 0.0, 0.0)
    assert drive.plausible(3, 2.9 * MAX_STEP, 0.0)
    assert not drive.plausible(4, 4.1 * MAX_STEP, 0.0)


@pytest.mark.parametrize("theta", [CFG["drive"]["travel_rad"] * 1.01, float("nan"),
                                   float("inf"), -CFG["drive"]["travel_rad"] * 1.5])
def test_beyond_the_travel_or_not_a_number_is_dropped(theta: float) -> None:
    drive = Drive.from_config(CFG, TS_S)
    assert not drive.plausible(0, theta, 0.0)
    assert drive.envelope.implausible == 1


def test_a_run_of_implausible_set_points_faults_the_drive_where_the_motor_is() -> None:
    drive = enabled_drive()
    drive.plausible(0, 0.0, 0.0)
    for k in range(1, RUN):
        assert not drive.plausible(k, 3.0, 0.01)
        assert drive.state == ENABLED
    drive.plausible(0, 0.0, 0.0)  # a sane one ends the run
    for k in range(RUN):
        drive.plausible(k + 1, 3.0, 0.01)
    assert drive.state == FAULT and drive.fault_code == BAD_COMMAND
    assert drive.tick(1.0, 0.01) == 0.01, "a faulted drive holds the motor where it was"


def test_a_following_error_beyond_its_bound_faults_the_drive() -> None:
    drive = enabled_drive()
    bound = CFG["drive"]["following_error_rad"]
    drive.command(0.001, 0.5, enable=True, fault_reset=False, theta_m_rad=0.0)
    assert drive.tick(0.002, 0.5 - bound * 0.99) == 0.5 and drive.state == ENABLED
    assert drive.tick(0.004, 0.5 - bound * 1.01) == pytest.approx(0.5 - bound * 1.01)
    assert drive.state == FAULT and drive.fault_code == FOLLOWING_ERROR
