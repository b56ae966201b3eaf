"""``hil design`` and ``hil identify`` as a user runs them (subprocess, JSON output)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rig.cli.main import main
from tests.conftest import DATA

TRUTHS = json.loads((DATA / "truths.json").read_text())


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli.main", *args], capture_output=True,
                          text=True, timeout=120)


def test_design_paper_point():
    out = hil("design", "--json", "--phase-margin", "80", "--crossover", "12.26",
              "--omega", "11.54")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert set(d) == {"alpha", "kd", "phase_margin_deg", "crossover_rad_s", "damping"}
    assert d["alpha"] == pytest.approx(0.889, abs=0.001)
    assert d["kd"] == pytest.approx(0.0139, abs=0.0002)
    assert d["phase_margin_deg"] == pytest.approx(80.0, abs=1.0)
    assert d["crossover_rad_s"] == pytest.approx(12.26, abs=0.01)
    assert d["damping"] == pytest.approx(0.06, abs=0.01)


def test_design_default_rule_is_well_damped(tmp_path):
    png = tmp_path / "nyquist.png"
    out = hil("design", "--json", "--omega", "11.54", "--nyquist", str(png))
    d = json.loads(out.stdout)
    assert d["crossover_rad_s"] == pytest.approx(1.7 * 11.54, rel=0.01)
    assert d["damping"] >= 0.5
    assert png.stat().st_size > 10_000


def test_design_rejects_crossover_below_omega():
    out = hil("design", "--crossover", "11", "--omega", "11.54")
    assert out.returncode == 2
    assert "crossover_rad_s = 11.0 must exceed omega_rad_s = 11.54" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("trace", ["nominal-noisefree", "nominal-noise1pct"])
def test_identify_reference_traces(trace):
    truth = TRUTHS[trace]
    out = hil("identify", str(DATA / f"{trace}.csv"), "--json", "--input-hold", "foh")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert set(got) == {"omega", "k", "tau", "mu"}
    assert got["omega"]["value"] == pytest.approx(truth["omega"], rel=0.002)
    assert got["k"]["value"] == pytest.approx(truth["k"], rel=0.005)
    assert got["tau"]["value"] == pytest.approx(truth["tau"], rel=0.01)
    assert got["mu"]["value"] == pytest.approx(truth["mu"], rel=0.05)
    for lock in got.values():
        assert truth["onset_s"] < lock["converged_at"] < truth["onset_s"] + 0.7


def test_identify_bad_file_gives_one_line(tmp_path, capsys):
    """In this process (hil's main, as the console script calls it): five starts of a process
    would cost more than the checks."""

    def hil(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        code = main(list(args))
        out = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out.out, out.err)

    bad = tmp_path / "bad.csv"
    bad.write_text("t,theta_m\n0,0\n")
    out = hil("identify", str(bad))
    assert out.returncode == 2
    assert out.stderr.strip() == f"error: {bad}: missing column(s) theta_ref, gauge; " \
                                 "expected t, theta_ref, theta_m, gauge"
    out = hil("identify", str(tmp_path / "none.csv"))
    assert out.returncode == 2 and "no such file" in out.stderr
    rows = "".join(f"{k * 0.002},0,0,0\n" for k in range(20))
    bad.write_text("t,theta_ref,theta_m,gauge\n" + rows.replace("0.01,0,0,0", "0.01,0,nan,0"))
    out = hil("identify", str(bad))
    assert out.returncode == 2 and out.stderr.strip() == (
        f"error: {bad}: line 7: theta_m = nan: must be a finite number")
    bad.write_text("t,theta_ref,theta_m,gauge\n" + rows.replace("0.012,", "0.004,"))
    out = hil("identify", str(bad))
    assert out.returncode == 2 and out.stderr.strip() == (
        f"error: {bad}: line 8: t = 0.004: must increase (the line before has 0.01)")
    bad.write_bytes(bytes(range(256)) * 4)
    out = hil("identify", str(bad))
    assert out.returncode == 2 and out.stderr.strip() == (
        f"error: {bad}: not a text CSV file; expected columns t, theta_ref, theta_m, gauge")


@pytest.mark.parametrize("lead_ticks", [0, 150])
def test_identify_reads_a_can_log_decoded_with_the_dbc(tmp_path, lead_ticks):
    """lead_ticks = 150: a bus log of the link's playout, each DRIVE_CMD on the bus 0.3 s before
    the tick it is due at (its SyncTick), is read as the drive applied it."""
    import can

    from protocol.frames import FrameEncoder
    from rig.records.samples import load_trace

    t, ref, theta, gauge = load_trace(DATA / "nominal-noisefree.csv")
    log = tmp_path / "bus.log"
    enc = FrameEncoder()
    with can.Logger(str(log)) as writer:
        for k in range(len(t)):
            ahead = k + lead_ticks
            cmd = [enc.encode("DRIVE_CMD", ThetaMRef=ref[ahead], Enable=1, SyncTick=ahead)] \
                if ahead < len(t) else []
            if k == 0:
                cmd = [enc.encode("DRIVE_CMD", ThetaMRef=ref[j], Enable=1, SyncTick=j)
                       for j in range(lead_ticks)] + cmd
            for frame in (*cmd, enc.encode("ENCODER", ThetaM=theta[k], Tick=k),
                          enc.encode("GAUGE", GaugeTorque=gauge[k], Tick=k)):
                frame.timestamp = 1000.0 + t[k]
                writer.on_message_received(frame)
    with log.open("a") as fh:
        fh.write("(1000.4 vcan0 18")  # the last line cut by a killed logger
    out = hil("identify", str(log), "--json", "--input-hold", "foh")
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip().endswith("skipped 1 lines that are no CAN frames "
                                       f"(line {3 * len(t) + 1})")
    got = json.loads(out.stdout)
    truth = TRUTHS["nominal-noisefree"]
    assert got["omega"]["value"] == pytest.approx(truth["omega"], rel=0.002)
    assert got["tau"]["value"] == pytest.approx(truth["tau"], rel=0.01)
