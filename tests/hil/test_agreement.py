"""The SIL/HIL settling agreement (tests/hil/test_scenarios.check_settling), offline on the golden
SIL summaries: what it accepts and what it refuses, for a well-damped and a ringing design."""

from __future__ import annotations

import json

import pytest

from tests.hil.test_scenarios import check_settling
from tests.rig.runs.test_sil_scenarios import GOLDEN


def _summary(name: str, **changes: float | None) -> dict:
    body = json.loads((GOLDEN / f"{name}.json").read_text())["summary"]
    return {**body, **{f"moves.{k}": v for k, v in changes.items()}}


@pytest.mark.parametrize(("name", "settling_shift_s", "agrees"), [
    ("paper-nominal", 0.4, True), ("paper-nominal", -0.4, True),
    ("paper-nominal", 0.6, False), ("paper-nominal", -0.6, False),
    # the paper's tuning rings ~6.5 s: its envelope halves in ~2 s
    ("paper-tuning", -1.0, True), ("paper-tuning", 1.5, True),
    ("paper-tuning", -2.5, False), ("paper-tuning", 2.5, False)])
def test_settling_agrees_within_the_ring_it_has(name, settling_shift_s, agrees):
    sil = _summary(name)
    hil = _summary(name, settling_excess_s_max=sil["moves.settling_excess_s_max"]
                   + settling_shift_s)
    if agrees:
        check_settling(sil, hil)
    else:
        with pytest.raises(AssertionError):
            check_settling(sil, hil)


def test_a_ringing_design_agrees_on_its_overshoot_and_settles_on_both_sides():
    sil = _summary("paper-tuning")
    overshoot = sil["moves.overshoot_pct_max"]
    check_settling(sil, _summary("paper-tuning", overshoot_pct_max=overshoot * 0.95))
    for hil in (_summary("paper-tuning", overshoot_pct_max=overshoot * 0.8),
                _summary("paper-tuning", settling_excess_s_max=None)):
        with pytest.raises(AssertionError):
            check_settling(sil, hil)
