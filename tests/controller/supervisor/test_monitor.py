"""Delay monitor at rest (controller/supervisor/monitor.py) in closed loop with the real plant.

The bundled delay-jump scenario up to its second move, with the gauge-noise draw (seed 5 and its
rig tick) whose jump at rest the prediction-error rms alone caught 3.0 s late: the mistuned loop
rang up slowly from its rest jitter meanwhile (ripple growth 2.7 against the scenario's 1.5).
"""

from __future__ import annotations

import pytest

from rig.scenario import load
from tests.controller.sil import TS, cached_run, ptp, variant

pytestmark = pytest.mark.slow

JUMP_S = 15.0  # the first delay jump of delay-jump (0.46 -> 0.56 s), at rest
SLOW_DRAW = {"gauge__seed": 5, "sil__first_tick": 5 * 7919}


def _first_jump(**overrides: object):
    return cached_run(variant(load("delay-jump"), moves=2, t_end_s=JUMP_S + 5.0, **SLOW_DRAW,
                              **overrides))


def _errors(run) -> list[float]:
    return [e["tick"] * TS for e in run.core.restart_events if e["reason"] == "error"]


def test_a_delay_jump_at_rest_is_found_by_checking_the_stored_samples() -> None:
    """With the monitor, the jump is an error trigger within 1.6 s (two agreeing checks on
    samples from after the new delay's first commands reached the drive, 0.56 s after the
    jump); without it, the rms of the prediction error gets there more than 2.5 s after. The
    tip is then quieter before the next move (5 s after the jump) than just after the jump."""
    watched, unwatched = _first_jump(), _first_jump(supervisor__monitor_rms_rad=0.0)
    assert unwatched.core.supervisor.delay_checks == 0
    assert len(_errors(unwatched)) == 1 and _errors(unwatched)[0] - JUMP_S > 2.5
    assert watched.core.supervisor.delay_checks > 0
    assert len(_errors(watched)) == 1 and 0.0 < _errors(watched)[0] - JUMP_S <= 1.6
    late, early = ptp(watched, JUMP_S + 4.0, JUMP_S + 5.0), ptp(watched, JUMP_S + 0.5, JUMP_S + 1.5)
    assert late <= max(early, 0.008), (late, early)


@pytest.mark.parametrize("name", ["gauge-drift", "paper-tuning"])
def test_the_delay_checks_leave_a_right_model_alone(name: str) -> None:
    """Where the prediction error goes above the monitor's level at rest (a drifting gauge
    offset, the paper's ringing tuning), the stored samples are checked, and no check calls a
    restart: a wrong delay that fits by chance is not found twice in a row."""
    run = cached_run(load(name))
    assert run.core.supervisor.delay_checks > 0
    assert _errors(run) == []
