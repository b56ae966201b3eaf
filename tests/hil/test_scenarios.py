"""HIL regression suite: every scenario over the real bus and the Zenoh link, in real time.

Run alone with ``pytest -m hil``. The bus backend comes from ``$HIL_BUS`` (e.g.
``socketcan:vcan0``); by default udp_multicast on a port of the test's own. Each scenario must meet
its expectations (mode "hil"), and agree with the same scenario in SIL within stated tolerances.
The runs go through flexhil's pytest fixture ``hil_rig`` (rig.testing.plugin): ``hil_rig.run``
is ``hil run`` on the test's own ports. The SIL side is each scenario's golden SIL metrics
(tests/rig/runs/golden, which tests/rig/runs/test_sil_scenarios.py checks a fresh ``hil sim``
reproduces).
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator
from pathlib import Path

import pytest

from protocol.bus import bus_from_env
from rig import scenario
from rig.cli.main import main as hil_main
from rig.testing.setup import RunResult
from tests.conftest import REPO
from tests.rig.runs.test_sil_scenarios import GOLDEN

SCENARIOS = sorted(p.stem for p in (REPO / "scenarios").glob("*.toml")
                   if not scenario.load(str(p)).sweep_axes)  # a map is hil sweep's, not a run's
# A run that failed while the host stopped the rig for longer than it absorbs is played again
# (up to STALL_REPLAYS times, each listed in the terminal summary); any other failure is rerun
# once (a shared 2-core VM starves the controller now and then), each rerun's reason listed too
STALL_REPLAYS = 3
pytestmark = [pytest.mark.hil, pytest.mark.timeout(900),
              pytest.mark.flaky(reruns=1, rerun_except="host stall")]
# SIL/HIL agreement: first lock values, each with its own draw of the gauge noise (HIL locks of ω
# scatter ~0.06 % sd about the truth, SIL's one draw is ~0.09 % above it) and the HIL round trip
# the transport jitter of the link
AGREE_OMEGA_PCT, AGREE_TAU_PCT, AGREE_SETTLING_S = 0.4, 2.0, 0.5
# ... and settling within AGREE_SETTLING_S or this share of SIL's, whichever is larger
AGREE_SETTLING_REL = 0.1
# A move that overshoots beyond the settling band rings (the paper's tuning, zeta ~ 0.06: ~50 %
# overshoot, settling ~6.5 s, the ring near the band for seconds): its settling time is known
# only to within the time its envelope needs to shrink by AGREE_RING_RATIO (stick-slip and the
# link's timing change the ring's amplitude; HIL runs settle 0.0-1.0 s before SIL), while its
# overshoot is well defined and agrees within AGREE_OVERSHOOT_REL
SETTLING_BAND_PCT, AGREE_RING_RATIO, AGREE_OVERSHOOT_REL = 5.0, 2.0, 0.1
HOST_TIMING = ("tick_lateness_p99_us", "tick_lateness_max_us", "controller_answer_p99_ms")
REPLAYED = "paper-nominal"  # the scenario whose run is also replayed (hil replay)


def bus_sets(hil_config) -> list[str]:
    """``--set`` items of the bus: ``$HIL_BUS`` (protocol.bus.bus_from_env), else the
    udp_multicast port the test's ``hil_config`` chose."""
    bus = bus_from_env(hil_config.cfg["bus"])
    return [f"bus.{key}={bus[key]}" for key in ("interface", "channel", "port")]


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_over_bus_and_link(name, hil_rig, hil_config):
    run = hil_rig.run(name, *bus_sets(hil_config), stall_replays=STALL_REPLAYS)
    hil = run.body
    with host_timing_told(run):
        assert run.passed, run.failed()
        assert hil["bus"]["lost_frames"] == 0 or name in ("link-loss", "controller-restart")
        if any(e.kind == "controller_restart" for e in scenario.load(name).events):
            return  # a process kill has no SIL counterpart
        check_agreement(json.loads((GOLDEN / f"{name}.json").read_text()), hil)  # SIL today
    if name == REPLAYED:
        check_replay(run.folder)


@contextlib.contextmanager
def host_timing_told(run: RunResult) -> Iterator[None]:
    """A failure inside says first how late the rig's ticks and the controller's answers were,
    and "host stall" where the host stopped the rig for longer than the run absorbs (the log
    shows only its first line for a rerun attempt)."""
    try:
        yield
    except AssertionError as failure:
        timing = {k: round(run.body["timing"][k]) for k in HOST_TIMING
                  if run.body.get("timing", {}).get(k) is not None}
        stall = "" if run.host_stall is None else f"{run.host_stall}; "
        raise AssertionError(f"{stall}host timing {timing}: {failure}") from None


def check_agreement(sil: dict, hil: dict) -> None:
    """The HIL run's metrics agree with the SIL run's: it locks ω and τ wherever SIL does, to
    the same first values within AGREE_*_PCT, and settles within the settling tolerances (a
    settling figure on one side only, e.g. no move made with an identified model, disagrees)."""
    for est, tol in (("omega", AGREE_OMEGA_PCT), ("tau", AGREE_TAU_PCT)):
        if not sil["estimates"][est]:
            continue  # SIL does not lock it: nothing to agree on
        assert hil["estimates"][est], f"SIL locks {est}, the HIL run never did"
        a, b = sil["estimates"][est][0]["value"], hil["estimates"][est][0]["value"]
        assert abs(b / a - 1) * 100 <= tol, (est, a, b)
    check_settling(sil["summary"], hil["summary"])


def check_settling(sil: dict, hil: dict) -> None:
    """The settling figures of two summaries agree (a figure on one side only disagrees):
    within AGREE_SETTLING_S or AGREE_SETTLING_REL of SIL's, and for a ringing design within
    the time SIL's ring envelope takes to shrink by AGREE_RING_RATIO, its overshoot within
    AGREE_OVERSHOOT_REL."""
    s_sil, s_hil = sil["moves.settling_excess_s_max"], hil["moves.settling_excess_s_max"]
    assert (s_sil is None) == (s_hil is None), (s_sil, s_hil)
    if s_sil is None:
        return
    tol = max(AGREE_SETTLING_S, AGREE_SETTLING_REL * s_sil)
    overshoot = sil["moves.overshoot_pct_max"]
    if overshoot > SETTLING_BAND_PCT:
        decay_per_s = math.log(overshoot / SETTLING_BAND_PCT) / s_sil  # overshoot -> band
        tol = max(tol, math.log(AGREE_RING_RATIO) / decay_per_s)
        assert hil["moves.overshoot_pct_max"] == pytest.approx(
            overshoot, rel=AGREE_OVERSHOOT_REL), (overshoot, hil["moves.overshoot_pct_max"])
    assert abs(s_hil - s_sil) <= tol, (s_sil, s_hil, tol)


def check_replay(folder: Path) -> None:
    """``hil replay`` of the run just recorded (in this process: its imports are done): the same
    build repeats every set point of its bus log; a tuning change does not (exit 1)."""
    assert hil_main(["replay", str(folder)]) == 0
    assert hil_main(["replay", str(folder), "--set", "tuning.crossover_ratio=1.3"]) == 1
