"""``hil init`` and where ``hil`` finds its configuration and scenarios: the working folder's
first, the bundled ones otherwise (DESIGN §6)."""

from __future__ import annotations

import subprocess
import sys

from rig import config, defaults, scenario
from rig.cli.main import main


def test_init_writes_a_rig_folder_that_hil_uses_at_once(tmp_path, monkeypatch, capsys):
    assert main(["init", str(tmp_path / "myrig")]) == 0
    rig = tmp_path / "myrig"
    assert (rig / "hil.toml").read_text() == defaults.CONFIG.read_text()
    bundled = sorted(p.name for p in defaults.SCENARIOS.glob("*.toml"))
    assert sorted(p.name for p in (rig / "scenarios").glob("*.toml")) == bundled
    assert "hil_sil" in (rig / "tests" / "test_scenarios.py").read_text()
    assert (rig / "pytest.ini").is_file() and (rig / "README.md").is_file()
    # an edited copy is the one used, and hil says so
    own = rig / "scenarios" / "paper-nominal.toml"
    own.write_text(own.read_text().replace('name = "paper-nominal"', 'name = "mine"'))
    monkeypatch.chdir(rig)
    assert config.locate(None) == config.DEFAULT_PATH
    assert config.origin(config.locate(None)) == "./hil.toml"
    assert scenario.load("paper-nominal").name == "mine"
    # a second init into the same folder is refused, one line
    capsys.readouterr()
    assert main(["init", str(rig)]) == 2
    assert "has files already" in capsys.readouterr().err


def test_outside_a_rig_folder_the_bundled_files_are_used(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = config.locate(None)
    assert path == defaults.CONFIG
    assert config.origin(path).startswith("bundled ")
    assert config.load()["rig"]["name"]
    assert scenario.load("paper-nominal").path.parent == defaults.SCENARIOS
    assert "paper-nominal" in scenario.known()


def test_init_into_a_file_is_one_line(tmp_path):
    target = tmp_path / "afile"
    target.write_text("")
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "init", str(target)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: hil init {target}: is a file, not a folder"
