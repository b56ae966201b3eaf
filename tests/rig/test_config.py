"""hil.toml loading: every key validated, one-line errors naming key, value and rule."""

import subprocess
import sys

import pytest

from protocol.errors import ConfigError
from rig import config


def test_defaults_load_and_every_rule_has_a_default():
    cfg = config.load()
    assert cfg["plant"]["payload_kg"] == 0.05
    assert cfg["bus"]["interface"] == "udp_multicast"


@pytest.mark.parametrize("override, message", [
    ("plant.payload_kg=-1", "--set: plant.payload_kg = -1: must be in [0.001, 10]"),
    ("plant.payload_kg=inf", "--set: plant.payload_kg = inf: must be a finite number"),
    ("plant.length_m=nan", "--set: plant.length_m = nan: must be a finite number"),
    ("bus.interface=can", '--set: bus.interface = "can": must be one of'),
    ("bus.port=80", "--set: bus.port = 80: must be in [1024, 65535]"),
    ("link.loss=1.5", "--set: link.loss = 1.5: must be in [0, 1]"),
    ("smith.adaptive=1", "--set: smith.adaptive = 1: must be true or false"),
    ("plant.mass=3", "--set: plant.mass = 3: unknown key"),
])
def test_bad_values_name_key_value_and_rule(override, message):
    with pytest.raises(ConfigError) as err:
        config.load(overrides=[override])
    assert str(err.value).startswith(message)


def test_unknown_and_missing_keys_in_file(tmp_path):
    text = open("hil.toml").read()
    bad = tmp_path / "hil.toml"
    bad.write_text(text.replace("[plant]", "[plant]\npayload_g = 50"))
    with pytest.raises(ConfigError, match="plant.payload_g = 50: unknown key"):
        config.load(bad)
    bad.write_text(text.replace("payload_kg = 0.05", ""))
    with pytest.raises(ConfigError, match=r"plant.payload_kg = \(missing\): missing key"):
        config.load(bad)


def test_cli_prints_one_line_and_exits_2():
    proc = subprocess.run([sys.executable, "-m", "rig.cli.main", "emulator", "--duration", "1",
                           "--set", "plant.payload_kg=-1"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: --set: plant.payload_kg = -1: must be in [0.001, 10]"
    assert "Traceback" not in proc.stderr


def test_the_playout_lead_must_leave_two_ticks_below_the_drives_limit():
    config.load(overrides=["link.playout_lead_s=0.99", "timing.set_point_max_lead_s=1.0"])
    with pytest.raises(ConfigError, match="link.playout_lead_s"):
        config.load(overrides=["link.playout_lead_s=0.998", "timing.set_point_max_lead_s=1.0"])


def test_the_prelock_tuning_needs_the_filtered_predictor():
    config.load(overrides=["smith.predictor=plain", "tuning.prelock.enabled=false"])
    with pytest.raises(ConfigError, match="tuning.prelock.enabled"):
        config.load(overrides=["smith.predictor=plain"])
