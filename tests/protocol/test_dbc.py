"""The DBC holds every frame of DESIGN §3 with scaling, units, ranges, cycle times and choices."""

from protocol.frames import bits_on_wire, choice_values, database, message
from protocol.timing import DRIVE_STATUS_PERIOD_S, HEARTBEAT_PERIOD_S, TS_S

FRAMES = {"SYNC": 2, "ENCODER": 2, "GAUGE": 2, "DRIVE_CMD": 2, "DRIVE_STATUS": 10,
          "HEARTBEAT_EMULATOR": 100, "HEARTBEAT_CONTROLLER": 100, "HEARTBEAT_GATEWAY": 100}


def test_every_frame_with_cycle_time_and_e2e_header():
    names = {m.name for m in database().messages}
    assert names == set(FRAMES)
    for name, period_ms in FRAMES.items():
        msg = message(name)
        assert msg.cycle_time == period_ms, name
        crc, counter = msg.get_signal_by_name("Crc"), msg.get_signal_by_name("Counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4), name
        assert counter.maximum == 14


def test_timing_comes_from_dbc():
    assert (TS_S, DRIVE_STATUS_PERIOD_S, HEARTBEAT_PERIOD_S) == (0.002, 0.010, 0.100)


def test_encoder_resolution_and_units():
    theta = message("ENCODER").get_signal_by_name("ThetaM")
    assert theta.scale <= 7e-5 and theta.unit == "rad"
    assert message("GAUGE").get_signal_by_name("GaugeTorque").unit == "N.m"
    assert message("DRIVE_STATUS").get_signal_by_name("MotorVoltage").unit == "V"


def test_state_and_fault_choices():
    assert choice_values("DRIVE_STATUS", "State") == {"DISABLED": 0, "ENABLED": 1, "FAULT": 2}
    assert choice_values("DRIVE_STATUS", "FaultCode")["WATCHDOG"] == 1


def test_bus_load_at_1_mbit_is_moderate():
    per_second = sum(bits_on_wire(8) * 1000 / ms for ms in FRAMES.values())
    assert 0.1 < per_second / 1e6 < 0.5
