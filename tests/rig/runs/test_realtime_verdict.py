"""A HIL run's real-time verdict (rig.runs.metrics.realtime_held): the rig's clock may fall
behind by what the link's playout lead (or the drive's watchdog, if longer) absorbs, no more;
and ``hil run``'s summary says when a host stall decided the run."""

from __future__ import annotations

from rig import config
from rig.cli.summary import print_run_summary
from rig.runs.metrics import realtime_held


def _late(seconds: float) -> dict:
    return {"tick_lateness_max_us": seconds * 1e6}


def test_the_rig_clock_may_fall_behind_by_the_playout_lead_and_no_more():
    cfg = config.load()
    lead = cfg["link"]["playout_lead_s"]
    assert realtime_held(_late(lead - 0.01), cfg) == {
        "held": True, "tick_lateness_max_s": lead - 0.01, "bound_s": lead}
    assert not realtime_held(_late(lead + 0.01), cfg)["held"]
    assert realtime_held({}, cfg)["held"]  # nothing recorded: no stall to tell


def test_without_a_playout_lead_the_drive_watchdog_bounds_it():
    cfg = config.load(overrides=["link.playout_lead_s=0"])
    watchdog = cfg["timing"]["watchdog_s"]
    assert realtime_held(_late(watchdog), cfg)["held"]
    assert not realtime_held(_late(watchdog + 0.01), cfg)["held"]


def test_the_summary_of_a_stalled_run_says_the_host_decided_it(tmp_path, capsys):
    body = {"scenario": "paper-nominal", "mode": "hil", "passed": False, "expectations": [],
            "realtime": {"held": False, "tick_lateness_max_s": 4.45, "bound_s": 0.3}}
    print_run_summary(body, tmp_path)
    said = " ".join(capsys.readouterr().out.split())
    assert "host stall: the rig's clock fell 4.45 s behind real time, more than the 0.3 s" in said
    body["realtime"] = {"held": True, "tick_lateness_max_s": 0.02, "bound_s": 0.3}
    print_run_summary(body, tmp_path)
    assert "host stall" not in capsys.readouterr().out
