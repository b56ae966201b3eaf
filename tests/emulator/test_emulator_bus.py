"""The emulator as a separate process on its own udp_multicast port, heard from the test process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from emulator.plant import PlantParams
from protocol.bus import open_bus
from protocol.frames import FrameChecker, message
from rig import config
from rig.records import tickcsv
from tests.buspeer import BusPeer
from tests.conftest import realtime, start_hil, stop, wait_for_frame

SENSOR_FRAMES = ("SYNC", "ENCODER", "GAUGE")
pytestmark = pytest.mark.timeout(120)


@realtime("frames are counted per second of wall time, within 5 %")
def test_sensor_frames_at_500_hz_with_valid_e2e(port, test_bus, tmp_path):
    proc = start_hil("emulator", "--duration", "12", "--quiet", port=port, log=tmp_path / "log")
    try:
        wait_for_frame(test_bus, message("SYNC").frame_id)
        peer = BusPeer(test_bus, script=lambda tick: None)
        peer.run_for(3.6)
    finally:
        stop(proc)
    checker = FrameChecker()
    t0 = peer.received[0].timestamp
    per_second = {name: np.zeros(3, int) for name in SENSOR_FRAMES}
    ticks = []
    for rx in peer.received:
        checked = checker.check(rx.frame)
        assert checked.verdict == "ok", (checked, rx.frame)
        if checked.name == "SYNC":
            ticks.append(checked.signals["Tick"])
        window = int(rx.timestamp - t0)
        if checked.name in per_second and window < 3:
            per_second[checked.name][window] += 1
    print({name: counts.tolist() for name, counts in per_second.items()})
    for name, counts in per_second.items():
        assert np.all(np.abs(counts - 500) <= 25), (name, counts)
    assert checker.lost_frames == 0
    assert np.all(np.diff(ticks) == 1), "SYNC tick counter must be monotonic and continuous"


def run_step(port, tmp_path, payload_kg: float, step_tick: int = 100,
             seconds: float = 4.0) -> dict[str, np.ndarray]:
    """Enable the drive, step the set point by 0.5 rad at ``step_tick``; returns the truth trace."""
    trace = tmp_path / f"truth-{payload_kg}.csv"
    test_bus = open_bus({**config.load()["bus"], "port": port})
    proc = start_hil("emulator", "--duration", str(seconds + 8), "--quiet", "--trace", str(trace),
                     "--set", f"plant.payload_kg={payload_kg}", port=port,
                     log=tmp_path / "log")
    try:
        wait_for_frame(test_bus, message("SYNC").frame_id)
        first: list[int] = []

        def script(tick: int):
            first.append(tick) if not first else None
            return (0.5 if tick - first[0] >= step_tick else 0.0), True, False

        BusPeer(test_bus, script).run_for(seconds)
    finally:
        stop(proc)
        test_bus.shutdown()
    return tickcsv.read(trace)


def oscillation_frequency(t: np.ndarray, x: np.ndarray) -> float:
    """Frequency [rad/s] from the zero crossings of ``x`` about its mean (linear interpolation)."""
    x = x - x.mean()
    idx = np.where(np.sign(x[1:]) != np.sign(x[:-1]))[0]
    crossings = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    return np.pi * (len(crossings) - 1) / (crossings[-1] - crossings[0])


@realtime("the test's peer answers each SYNC: a stall above watchdog_s faults the drive")
def test_step_follows_motor_model_and_link_rings_at_omega(fresh_port, tmp_path):
    omegas = {}
    for payload in (0.05, 0.10):
        tr = run_step(fresh_port(), tmp_path, payload)
        step_at = np.argmax(tr["theta_m_ref_applied_rad"] > 0.25)
        t = tr["t_s"][step_at:] - tr["t_s"][step_at]
        theta_m = tr["theta_m_rad"][step_at:]
        mu = 0.03
        model = 0.5 * (1 - (1 + t / mu) * np.exp(-t / mu))
        # the link's reaction torque (peak ~0.7 N·m against the loop's ~143 N·m/rad stiffness)
        # pulls theta_m off M(s) by a few percent of the step; no overshoot beyond that.
        assert np.max(np.abs(theta_m - model)) < 0.05 * 0.5
        assert theta_m.max() < 0.5 * 1.02
        rise = t[np.argmax(theta_m > 0.45)] - t[np.argmax(theta_m > 0.05)]
        model_rise = t[np.argmax(model > 0.45)] - t[np.argmax(model > 0.05)]
        assert abs(rise - model_rise) < 0.1 * model_rise
        ring = t > 0.5
        omegas[payload] = oscillation_frequency(t[ring], tr["gauge_true_nm"][step_at:][ring])
        truth = PlantParams.from_config(config.load(
            overrides=[f"plant.payload_kg={payload}"])).omega
        print(f"payload {payload} kg: omega {omegas[payload]:.4f} rad/s, truth {truth:.4f}")
        assert abs(omegas[payload] / truth - 1) < 0.01
    assert abs(omegas[0.05] / omegas[0.10] / np.sqrt(2) - 1) < 0.01


@realtime("the peer's script is timed by the SYNCs it hears: a stall shifts its phases")
def test_watchdog_faults_and_holds_until_explicit_reset(port, test_bus, tmp_path):
    trace = tmp_path / "truth.csv"
    proc = start_hil("emulator", "--duration", "14", "--quiet", "--trace", str(trace),
                     port=port, log=tmp_path / "log")
    phases: list[int] = []

    def script(tick: int):
        phases.append(tick) if not phases else None
        k = tick - phases[0]
        if k < 400:
            return 0.2, True, False          # enabled, at 0.2 rad
        if k < 700:
            return None                      # controller silent: watchdog
        if k < 900:
            return 0.4, True, False          # commands resume, no explicit reset
        if k < 920:
            return 0.4, False, True          # fault reset
        return 0.4, True, False              # explicit enable

    try:
        wait_for_frame(test_bus, message("SYNC").frame_id)
        peer = BusPeer(test_bus, script)
        peer.run_for(3.0)
    finally:
        stop(proc)
    tr = tickcsv.read(trace)
    tick = tr["tick"].astype(int)
    last_cmd = max(k for k in peer.sent_cmds if k - phases[0] < 400)
    fault_rows = np.where(tr["drive_state"] == 2)[0]
    assert fault_rows.size, "the drive never reported a fault"
    fault_tick = tick[fault_rows[0]]
    assert tr["fault_code"][fault_rows[0]] == 1  # WATCHDOG
    watchdog_ticks = round(config.load()["timing"]["watchdog_s"] / 0.002)
    taken = tick[np.argmax(tr["cmd_due_tick"] == last_cmd)]  # the drive took the last one then
    assert taken - last_cmd <= 25, "taken within 50 ms of the tick it answers"
    assert fault_tick - taken == watchdog_ticks, (fault_tick, taken, last_cmd)
    resumed = (tick >= phases[0] + 720) & (tick < phases[0] + 900)
    assert np.all(tr["drive_state"][resumed] == 2), "commands alone must not clear the fault"
    assert np.max(np.abs(tr["theta_m_rad"][resumed] - 0.2)) < 0.01, "the drive must hold"
    end = (tick >= phases[0] + 1300) & (tick < phases[0] + 1450)
    assert np.all(tr["drive_state"][end] == 1)
    assert abs(tr["theta_m_rad"][end][-1] - 0.4) < 0.01


@realtime("the SYNC rate is measured on the wall clock, within 5 %")
def test_bad_frames_are_dropped_and_counted_and_the_cycle_holds(port, test_bus, tmp_path):
    import can

    from protocol import e2e

    summary = tmp_path / "summary.json"
    trace = tmp_path / "truth.csv"
    proc = start_hil("emulator", "--duration", "12", "--quiet", "--trace", str(trace),
                     "--summary", str(summary), port=port, log=tmp_path / "log")
    peer = BusPeer(test_bus, lambda tick: (0.1, True, False))

    def raw_cmd(theta: float, counter: int) -> bytearray:
        data = bytearray(message("DRIVE_CMD").encode(
            {"Crc": 0, "Counter": 0, "Enable": 1, "FaultReset": 0, "ThetaMRef": theta,
             "SyncTick": 0}, strict=False))
        e2e.protect(data, 0x101, counter)
        return data

    def frame(data) -> can.Message:
        return can.Message(arbitration_id=0x101, data=data, is_extended_id=False)

    def flipped(last: can.Message) -> can.Message:
        data = bytearray(last.data)
        data[4] ^= 0x01
        return frame(data)

    def out_of_range(last: can.Message) -> can.Message:
        return frame(raw_cmd(9.0, (e2e.counter_of(last.data) + 1) % e2e.COUNTER_MODULO))

    bad_frames = [
        lambda last: last,                                            # repeated counter
        flipped,                                                      # bad CRC
        lambda last: frame(last.data[:5]),                            # wrong DLC
        lambda last: can.Message(arbitration_id=0x3F0, data=bytes(8), is_extended_id=False),
        out_of_range,
    ]

    try:
        wait_for_frame(test_bus, message("SYNC").frame_id)
        first = []

        def script(tick: int):
            if not first:
                first.append(tick)
                peer.inject.update({tick + 200 + 50 * i: list(bad_frames)
                                    for i in range(5)})
            return 0.1, True, False

        peer.script = script
        peer.run_for(2.5)
    finally:
        assert stop(proc) == 0
    counts = json.loads(summary.read_text())["received"]
    print(counts)
    for verdict in ("repeated", "bad_crc", "wrong_length", "unknown_id", "out_of_range"):
        assert counts.get(verdict) == 5, (verdict, counts)
    tr = tickcsv.read(trace)
    assert np.all(np.diff(tr["tick"]) == 1)
    assert np.max(tr["theta_m_ref_applied_rad"]) <= 0.1 + 1e-9, \
        "a dropped set point must never apply"
    sync_times = [rx.timestamp for rx in peer.received if rx.frame.arbitration_id == 0x80]
    rate = (len(sync_times) - 1) / (sync_times[-1] - sync_times[0])
    assert abs(rate / 500 - 1) < 0.05


@realtime("the peer's script is timed by the SYNCs it hears: a stall shifts its phases")
def test_implausible_set_points_are_dropped_and_a_run_of_them_faults_the_drive(port, test_bus,
                                                                                 tmp_path):
    """DESIGN §3 safety envelope: one DRIVE_CMD with valid E2E jumping θm* 0 -> 3 rad is dropped
    (the motor stays); implausible_fault_count of them in a row fault the drive (BAD_COMMAND),
    which holds until an explicit reset."""
    summary, trace = tmp_path / "summary.json", tmp_path / "truth.csv"
    proc = start_hil("emulator", "--duration", "12", "--quiet", "--trace", str(trace),
                     "--summary", str(summary), port=port, log=tmp_path / "log")
    run = config.load()["drive"]["implausible_fault_count"]
    phases: list[int] = []

    def script(tick: int):
        phases.append(tick) if not phases else None
        k = tick - phases[0]
        if k == 300 or 500 <= k < 500 + run:
            return 3.0, True, False          # a jump of 3 rad in one tick
        if 700 <= k < 720:
            return 0.0, False, True          # fault reset
        return 0.0, True, False

    try:
        wait_for_frame(test_bus, message("SYNC").frame_id)
        BusPeer(test_bus, script).run_for(2.0)
    finally:
        assert stop(proc) == 0
    counts = json.loads(summary.read_text())["received"]
    tr = tickcsv.read(trace)
    tick = tr["tick"].astype(int) - phases[0]
    assert counts["implausible"] == 1 + run, counts
    assert np.max(np.abs(tr["theta_m_rad"])) < 0.01, "the motor must not follow the jump"
    assert np.all(tr["drive_state"][(tick > 320) & (tick < 500)] == 1), "one jump: no fault"
    faulted = (tick > 500 + run + 20) & (tick < 700)
    assert np.all(tr["drive_state"][faulted] == 2)
    assert np.all(tr["fault_code"][faulted] == 2)  # BAD_COMMAND
    assert np.all(tr["drive_state"][(tick > 760) & (tick < 950)] == 1), "reset and enabled again"
