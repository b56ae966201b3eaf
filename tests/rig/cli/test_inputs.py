"""Bad input on the command line gives one line naming the field and its range, exit 2, and
starts nothing (the rows of the trustworthy-runs issue, as a user typed them)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import REPO

WITHOUT = ("import sys; sys.modules[sys.argv.pop(1)] = None  # as if not installed\n"
           "from rig.cli.main import main; sys.exit(main(sys.argv[1:]))")


def hil(*args: str, cwd=REPO, without: str | None = None) -> subprocess.CompletedProcess:
    """``hil ARGS`` in a child process; ``without``: a package it cannot import."""
    command = ["-m", "rig.cli.main"] if without is None else ["-c", WITHOUT, without]
    return subprocess.run([sys.executable, *command, *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    return line


@pytest.mark.parametrize("value", ["inf", "1e400", "nan"])
def test_a_payload_that_is_no_finite_number_is_refused_before_anything_starts(value, tmp_path):
    line = one_line_error(hil("run", "paper-nominal", "--runs", str(tmp_path), "--set",
                              f"plant.payload_kg={value}"))
    assert line.startswith("error: --set: plant.payload_kg = ")
    assert "finite" in line or "must be in" in line
    assert not list(tmp_path.iterdir()), "no run folder: nothing was run"


@pytest.mark.parametrize("name, hint", [("x.xyz", "unknown format; use one of .log"),
                                        ("x.mf4", "asammdf")])
def test_an_unsupported_bus_log_is_one_line(name, hint, tmp_path):
    line = one_line_error(hil("gateway", "--duration", "1", "--bus-log", str(tmp_path / name),
                              without="asammdf"))
    assert hint in line, line


@pytest.mark.parametrize("name, hint", [
    ("bus.xyz", "error: --bus-log bus.xyz: unknown format; use one of .log, .asc, .blf"),
    ("bus.mf4", "error: --bus-log bus.mf4: .mf4 needs the optional asammdf package")])
def test_hil_run_refuses_a_bus_log_format_before_anything_starts(name, hint, tmp_path):
    """Without asammdf (a library install without the mf4 extra), .mf4 is refused too."""
    line = one_line_error(hil("run", "paper-nominal", "--runs", str(tmp_path), "--bus-log", name,
                              without="asammdf"))
    assert line.startswith(hint), line
    assert not list(tmp_path.iterdir()), "no run folder: nothing was run"


def test_a_misspelt_table_in_a_scenario_is_refused_with_a_hint(tmp_path):
    text = (REPO / "scenarios" / "paper-nominal.toml").read_text().replace("[[expect]]",
                                                                            "[[expects]]")
    (tmp_path / "typo.toml").write_text(text)
    line = one_line_error(hil("sim", str(tmp_path / "typo.toml"), "--runs", str(tmp_path)))
    assert "expects" in line and "did you mean" in line and "expect" in line, line


@pytest.mark.parametrize("args, field", [(["--rate", "0"], "--rate"),
                                         (["--valid-share", "1.5"], "--valid-share"),
                                         (["--frames", "-1"], "--frames")])
def test_bench_flood_checks_its_flags(args, field):
    assert one_line_error(hil("bench", "flood", *args)).startswith(f"error: {field} = ")


def test_a_missing_certificate_is_told_before_any_process_starts(tmp_path):
    line = one_line_error(hil("run", "paper-nominal", "--runs", str(tmp_path), "--set",
                              "link.security.mode=mtls"))
    assert "needed by mode mtls" in line and "hil keys" in line, line
    assert not list(tmp_path.iterdir()), "no run folder: nothing was run"
