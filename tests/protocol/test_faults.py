"""The fault registry: owners, ranges, scenario events, command-line values (protocol.faults)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.faults import COMMANDS, EVENTS, KINDS, FaultValueError, owner, parse_request
from rig import config


def test_faults_go_to_the_process_that_owns_them():
    assert owner("delay") == "gateway"
    assert owner("link-cut") == "gateway"
    assert owner("payload") == "emulator"
    assert owner("corrupt", 0x181) == "emulator"   # ENCODER, sent by the emulator
    assert owner("corrupt", 0x101) == "gateway"    # DRIVE_CMD, carried by the gateway
    assert owner("controller-restart") == "run"
    with pytest.raises(ValueError):
        owner("melt")
    with pytest.raises(ValueError):
        owner("corrupt")
    with pytest.raises(KeyError):
        owner("corrupt", 0x999)


def test_every_fault_hil_fault_can_send_can_be_scripted_and_a_process_kill_too():
    assert {kind.name for kind in EVENTS.values() if kind.command} == set(COMMANDS)
    assert [e for e, kind in EVENTS.items() if not kind.command] == ["controller_restart"]
    assert all(event == kind.name.replace("-", "_") for event, kind in EVENTS.items())
    assert "controller-restart" not in COMMANDS and "corrupt" in COMMANDS


def test_the_hil_toml_keys_a_fault_changes_have_the_fault_s_range():
    for kind in KINDS.values():
        if kind.config_key:
            assert config.RULES[kind.config_key] == (float, (kind.low, kind.high)), kind.name


@pytest.mark.parametrize("name, value", [("payload", 0.0), ("payload", math.inf),
                                         ("payload", math.nan), ("delay", -3.0),
                                         ("link-cut", -1.0), ("corrupt", 2.5),
                                         ("gauge-noise", 2.0)])
def test_values_outside_the_range_are_refused(name, value):
    assert KINDS[name].problem(value) == KINDS[name].rule


@given(name=st.sampled_from(sorted(KINDS)), value=st.floats(allow_nan=True))
def test_problem_is_none_exactly_inside_the_range(name, value):
    kind = KINDS[name]
    inside = math.isfinite(value) and kind.low <= value <= kind.high and (
        not kind.whole or value.is_integer())
    assert (kind.problem(value) is None) == inside


@given(text=st.text(max_size=12))
def test_any_command_line_text_parses_or_names_the_field(text):
    try:
        value, frame_id = parse_request("delay", [text])
    except FaultValueError as err:
        assert str(err).startswith("fault delay: delay_s = ")
    else:
        assert frame_id is None and KINDS["delay"].problem(value) is None


@pytest.mark.parametrize("args, expected", [(("delay", ["0.8s"]), (0.8, None)),
                                            (("gauge-drift", ["0.01N·m/s"]), (0.01, None)),
                                            (("corrupt", ["0x181", "5"]), (5.0, 0x181))])
def test_values_parse_with_their_units(args, expected):
    assert parse_request(*args) == expected


def test_a_process_kill_is_not_a_fault_to_send():
    with pytest.raises(FaultValueError, match="kind = controller-restart: must be one of"):
        parse_request("controller-restart", ["1"])
