"""A run folder says what ran (rig.runs.folder.describe): the effective configuration, the scenario
file as played, flexhil's version and commit, the command line, Python and the packages."""

from __future__ import annotations

import json
import subprocess
import sys

from rig import config, scenario
from rig.runs.folder import describe, flexhil_version
from rig.runs.orchestrator import bus_log_path
from tests.conftest import REPO


def test_the_folder_holds_the_effective_config_the_scenario_and_the_versions(tmp_path):
    scen = scenario.load(str(REPO / "scenarios" / "payload-change.toml"))
    cfg = scen.config(config.load(REPO / "hil.toml", ["gauge.seed=7"]))
    describe(tmp_path, cfg, scen)
    again = config.load(tmp_path / "config.toml")
    assert again == cfg, "config.toml is a hil.toml that gives the same configuration"
    assert again["gauge"]["seed"] == 7
    assert again["plant"]["payload_kg"] == scen.overrides["plant.payload_kg"]
    assert (tmp_path / "scenario.toml").read_text() == scen.path.read_text()
    version = json.loads((tmp_path / "version.json").read_text())
    assert version["flexhil"] == flexhil_version() != "unknown"
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    assert version["git_commit"] == head
    assert version["packages"]["python-can"] and version["python"].startswith("3.")


def test_hil_version_prints_the_version():
    out = subprocess.run([sys.executable, "-m", "rig.cli.main", "--version"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"hil (flexhil) {flexhil_version()}"


def test_a_bare_bus_log_name_goes_in_the_run_folder_a_path_where_it_says(tmp_path):
    folder = tmp_path / "runs" / "x"
    assert bus_log_path(folder, None) == folder / "bus.log"
    assert bus_log_path(folder, "bus.blf") == folder / "bus.blf"
    assert bus_log_path(folder, str(tmp_path / "logs" / "a.asc")) == tmp_path / "logs" / "a.asc"


def test_a_link_password_is_not_written_into_the_run_folder(tmp_path):
    from rig.runs.folder import HIDDEN

    cfg = config.load(REPO / "hil.toml", ["link.security.password=s3cret"])
    scen = scenario.load("paper-nominal")
    describe(tmp_path, cfg, scen)
    text = (tmp_path / "config.toml").read_text()
    assert "s3cret" not in text and HIDDEN in text
    assert cfg["link"]["security"]["password"] == "s3cret", "the run's own config is untouched"


def test_a_link_password_on_the_command_line_is_not_recorded(tmp_path, monkeypatch):
    from rig.runs.folder import HIDDEN

    argv = ["hil", "run", "--set", "link.security.password=s3cret", "--set", "plant.payload_kg=1"]
    monkeypatch.setattr(sys, "argv", argv)
    describe(tmp_path, config.load(REPO / "hil.toml"), scenario.load("paper-nominal"))
    command = json.loads((tmp_path / "version.json").read_text())["command"]
    assert command == [*argv[:3], f"link.security.password={HIDDEN}", *argv[4:]]
