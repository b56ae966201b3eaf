"""SIL and HIL on a jittery, lossy link (10 ms jitter, 2 % loss in each direction): SIL models the
link as the gateway applies it (rig.link.simlink) and draws each frame's jitter and loss from the
same seed and key (its CAN id and rig tick). Its tick 0 set to the rig tick the HIL run's scenario
started at (``sil.first_tick``), SIL's frames get the draws the HIL run's got, and one ``hil run``
of paper-nominal's first two moves agrees with that ``hil sim`` within the suite's SIL/HIL
tolerances (tests/hil/test_scenarios.py), and on the link's own figures: the round trip the
gateway restamps (due tick - answered tick) and the share of the run's ticks whose sensors the
controller missed.

The supervisor's error threshold is raised to 0.01 rad (as for host stalls without a playout
lead, tests/rig/runs/test_sil_stalls.py): at the default 0.006 rad the jitter's prediction-error
spikes are taken for a plant change, in SIL and HIL alike, and the restart's provisional tuning
makes the next move ring (~60 % overshoot), which is the controller's matter, not the link's.
"""

from __future__ import annotations

import json

import pytest

from protocol.frames import TICK_STAMP_MODULO
from protocol.timing import TS_S
from rig.records import tickcsv, trace
from rig.runs.evaluate import evaluate_sil
from rig.runs.sil import simulate
from tests.conftest import first_moves
from tests.hil.test_scenarios import (
    AGREE_OMEGA_PCT,
    AGREE_TAU_PCT,
    STALL_REPLAYS,
    bus_sets,
    check_settling,
)

LINK_SETS = ("link.jitter_s=0.01", "link.loss=0.02", "supervisor.error_threshold_rad=0.01")
SETTLING_BAND, MOVE_RAD = 0.05, 0.5  # the ±5 % settling band of paper-nominal's moves [rad]
RIPPLE_IN_BAND = 0.5  # settling times compare while the ripple fills at most this of the band
AGREE_RIPPLE_REL = 0.3
REPORTED = ("moves.overshoot_pct_max", "moves.settling_excess_s_max",
            "moves.steady_state_error_rad_max", "moves.final_ripple_rad_max",
            "omega.lock_error_pct", "tau.lock_error_pct")
FILLED_REL = 0.05  # the same ticks' sensors are lost in both (the HIL bus may lose a few more)
pytestmark = [pytest.mark.hil, pytest.mark.timeout(600), pytest.mark.flaky(reruns=1),
              pytest.mark.realtime("a host stall longer than the playout lead moves set points")]


def test_sil_and_hil_agree_on_a_jittery_lossy_link(hil_rig, hil_config, tmp_path) -> None:
    played = str(first_moves("paper-nominal", 2, tmp_path))  # the identifying move, a tuned one
    run = hil_rig.run(played, *bus_sets(hil_config), *LINK_SETS, stall_replays=STALL_REPLAYS)
    hil = run.body
    ticks = trace.read(run.folder / "trace.csv")
    first_tick = int(ticks["tick"][0]) - round(float(ticks["t_s"][0]) / TS_S)
    scen = hil_config.scenario(played, (*LINK_SETS, f"sil.first_tick={first_tick}"))
    # the run went through: every process to the end, every move scored (a run cut short has
    # figures of the moves it made, which could agree with SIL's); paper-nominal's expectations
    # are for the nominal link and not met on this one, in SIL either, so not asserted here
    print("HIL expectations not met on this link:", run.failed())
    assert not hil["cut_short"], hil.get("reason")
    assert len(hil["moves"]) == len(scen.moves), hil.get("incomplete_moves")
    result = simulate(scen.config(hil_config.cfg), scen)
    sil = evaluate_sil(result, scen, mode="hil")
    gateway = json.loads((run.folder / "gateway.json").read_text())
    n = len(result.trace["t_s"])
    stepped = set(tickcsv.read(run.folder / "controller-1.csv")["tick"].astype(int).tolist())
    missed = [(first_tick + k) % TICK_STAMP_MODULO not in stepped for k in range(n)]
    hil_filled, sil_filled = sum(missed) / n, result.link["filled_ticks"] / n
    print(f"\nround trip p50/p99 [ms]: HIL {gateway['round_trip']['p50_us'] / 1e3:.0f}/"
          f"{gateway['round_trip']['p99_us'] / 1e3:.0f}, SIL "
          f"{result.link['round_trip_p50_s'] * 1e3:.0f}/{result.link['round_trip_p99_s'] * 1e3:.0f}"
          f"; filled ticks HIL {hil_filled:.2%}, SIL {sil_filled:.2%}")
    for q in ("p50", "p99"):
        assert gateway["round_trip"][f"{q}_us"] * 1e-6 == pytest.approx(
            result.link[f"round_trip_{q}_s"], abs=TS_S), q
    assert hil_filled == pytest.approx(sil_filled, rel=FILLED_REL)
    for est, tol in (("omega", AGREE_OMEGA_PCT), ("tau", AGREE_TAU_PCT)):
        a, b = sil["estimates"][est][0]["value"], hil["estimates"][est][0]["value"]
        print(f"{est} first lock: SIL {a:.4f}, HIL {b:.4f}")
        assert abs(b / a - 1) * 100 <= tol, (est, a, b)
    for name, body in (("SIL", sil), ("HIL", hil)):
        print(name, {k: body["summary"][k] for k in REPORTED})
    r_sil = sil["summary"]["moves.final_ripple_rad_max"]
    r_hil = hil["summary"]["moves.final_ripple_rad_max"]
    if max(r_sil, r_hil) > RIPPLE_IN_BAND * SETTLING_BAND * MOVE_RAD:
        # the jitter's ripple (~22 mrad) nearly fills the ±5 % band (25 mrad): when a move
        # settles into it is a knife edge (1.0 or 3.8 s by the last draws), so compare the ripple
        assert r_hil == pytest.approx(r_sil, rel=AGREE_RIPPLE_REL), (r_sil, r_hil)
        return
    check_settling(sil["summary"], hil["summary"])
