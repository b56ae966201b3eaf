"""HIL regression suite: every scenario over the real bus and the Zenoh link, in real time.

Run alone with ``pytest -m hil``. The bus backend comes from ``$HIL_BUS`` (e.g.
``socketcan:vcan0``); by default udp_multicast on a port of the test's own. Each scenario must meet
its expectations (mode "hil"), and agree with the same scenario in SIL within stated tolerances.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.bus import bus_from_env
from rig import config, scenario
from rig.runs.pipeline import run_sil
from tests.conftest import REPO

SCENARIOS = sorted(p.stem for p in (REPO / "scenarios").glob("*.toml"))
# one rerun: a scenario runs in real time on a shared 2-core VM whose scheduling stalls of up to
# 0.6 s (a controller that falls behind by more than the link delay) are not the rig's to remove
pytestmark = [pytest.mark.hil, pytest.mark.timeout(600), pytest.mark.flaky(reruns=1)]
# SIL/HIL agreement: lock values (the HIL round trip carries the transport jitter of the link)
AGREE_OMEGA_PCT, AGREE_TAU_PCT, AGREE_SETTLING_S = 0.3, 2.0, 0.5
# ... and settling within AGREE_SETTLING_S or this share of SIL's, whichever is larger: a lightly
# damped ring (the paper's tuning, zeta ~ 0.06, settling ~6.5 s) leaves its 5 % band at a peak,
# peaks are 0.27 s apart and each ~17 % below the one before, so a 20-40 % difference in ring
# amplitude (stick-slip, noise) moves its settling by one or two half periods
AGREE_SETTLING_REL = 0.1


def bus_overrides(port: int) -> list[str]:
    """``--set`` items of the bus: ``$HIL_BUS`` (protocol.bus.bus_from_env), else udp_multicast
    on the test's own port."""
    base = config.load(REPO / "hil.toml")["bus"]
    bus = bus_from_env({**base, "port": port})
    return [arg for key in ("interface", "channel", "port")
            for arg in ("--set", f"bus.{key}={bus[key]}")]


def run_hil(name: str, port: int, runs: Path) -> tuple[int, dict]:
    cmd = [sys.executable, "-m", "rig.cli.main", "run", name, "--runs", str(runs),
           *bus_overrides(port), "--set", f"link.endpoint=tcp/127.0.0.1:{port}"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=580)
    print(proc.stdout[-3000:], proc.stderr[-2000:])
    folders = sorted(runs.glob(f"{name}-*"))
    assert folders, f"no run folder for {name}"
    return proc.returncode, json.loads((folders[-1] / "metrics.json").read_text())


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_over_bus_and_link(name, port, tmp_path):
    rc, hil = run_hil(name, port, tmp_path)
    failed = [x for x in hil["expectations"] if not x["ok"]]
    assert rc == 0 and hil["passed"], failed
    assert hil["bus"]["lost_frames"] == 0 or name in ("link-loss", "controller-restart")
    scen = scenario.load(name)
    if any(e.kind == "controller_restart" for e in scen.events):
        return  # a process kill has no SIL counterpart
    sil, _ = run_sil(scen, config.load(REPO / "hil.toml"), tmp_path / "sil", compare=False)
    for est, tol in (("omega", AGREE_OMEGA_PCT), ("tau", AGREE_TAU_PCT)):
        if sil["estimates"][est] and hil["estimates"][est]:
            a, b = sil["estimates"][est][0]["value"], hil["estimates"][est][0]["value"]
            assert abs(b / a - 1) * 100 <= tol, (est, a, b)
    s_sil = sil["summary"]["moves.settling_excess_s_max"]
    s_hil = hil["summary"]["moves.settling_excess_s_max"]
    if s_sil is not None and s_hil is not None:
        assert abs(s_hil - s_sil) <= max(AGREE_SETTLING_S, AGREE_SETTLING_REL * s_sil), \
            (s_sil, s_hil)
