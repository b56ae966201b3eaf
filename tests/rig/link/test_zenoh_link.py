"""The operator link end to end: `zenoh` interface -> `hil gateway` -> rig bus (and back).

Real processes and sessions: the gateway (and the emulator) run as `hil` subprocesses on the
test's own udp_multicast port, with a Zenoh TCP port derived from it; the test talks to the rig
through `can.Bus(interface="zenoh")` and listens to the rig bus with a udp_multicast bus.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import can
import numpy as np
import pytest
import zenoh

from protocol.frames import FrameChecker, FrameEncoder, database, message
from protocol.link import FaultCommand, LinkKeys
from protocol.sessions import session_config
from protocol.timing import TS_S
from rig.console.faults import send_fault
from tests.buspeer import Background
from tests.conftest import REPO, realtime
from tests.nodes import Nodes, endpoint_of

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow]

FORWARD_DELAY_S = 0.46  # hil.toml link.forward_delay_s
RATE_HZ = 500
DRIVE_CMD = message("DRIVE_CMD").frame_id
DRIVE_STATUS = message("DRIVE_STATUS")
HEARTBEAT_GATEWAY = message("HEARTBEAT_GATEWAY").frame_id
SYNC_ID = message("SYNC").frame_id
ANSWER_MODULO, ANSWER_RAD_PER_TICK = 6000, 1e-3  # a late answer's set point names its tick
DISABLED, ENABLED, FAULT = 0, 1, 2
WATCHDOG = 1
WATCHDOG_S = 0.2  # hil.toml timing.watchdog_s


def start_gateway(nodes: Nodes) -> subprocess.Popen:
    return nodes.start("gateway", "--quiet", "--summary", str(nodes.tmp_path / "gateway.json"))


def start_emulator(nodes: Nodes, seconds: float) -> subprocess.Popen:
    return nodes.start("emulator", "--quiet", "--zenoh", "--duration", str(seconds),
                       "--summary", str(nodes.tmp_path / "emulator.json"))


def console_bus(port: int) -> can.BusABC:
    """The console's view of the rig, once the gateway's heartbeat came back through it."""
    bus = can.Bus(interface="zenoh", channel="hil/bench1", endpoint=endpoint_of(port),
                  connect_timeout_s=30.0)
    end = time.monotonic() + 20
    while time.monotonic() < end:
        frame = bus.recv(0.2)
        if frame is not None and frame.arbitration_id == HEARTBEAT_GATEWAY:
            return bus
    bus.shutdown()
    pytest.fail("no HEARTBEAT_GATEWAY through can/up within 20 s")


def hil_faults(port: int, *commands: tuple[str, ...]) -> list[dict]:
    """Run ``hil fault ARGS --json`` for each of ``commands`` side by side against the test's
    gateway; returns their acks in order."""
    procs = [subprocess.Popen([sys.executable, "-m", "rig.cli.main", "fault", *args, "--json",
                               "--set", f"link.endpoint={endpoint_of(port)}"], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for args in commands]
    acks = []
    for proc in procs:
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        acks.append(json.loads(out))
        assert acks[-1]["error"] is None
    return acks


def hil_fault(port: int, *args: str) -> dict:
    return hil_faults(port, args)[0]


@dataclass
class Collector(Background):
    """Records the frames of one bus in a thread: frame id -> [(timestamp [s], frame)]."""

    bus: can.BusABC
    frames: dict[int, list[tuple[float, can.Message]]] = field(default_factory=dict)

    def _background(self) -> None:
        while not self._stop.is_set():
            frame = self.bus.recv(0.1)
            if frame is not None:
                self.frames.setdefault(frame.arbitration_id, []).append((frame.timestamp, frame))

    def of(self, frame_id: int) -> list[tuple[float, can.Message]]:
        return list(self.frames.get(frame_id, []))


@dataclass
class Commander(Background):
    """Sends DRIVE_CMD at RATE_HZ on absolute deadlines; frame i carries SyncTick = i and the
    bits of ``mode`` (enable or reset) at that moment. ``sent[i]`` is its wall time [s]."""

    bus: can.BusABC
    n: int
    mode: str = "idle"
    sent: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.sent = np.full(self.n, np.nan)
        super().__post_init__()

    def _background(self) -> None:
        self.run()

    def run(self) -> np.ndarray:
        encoder = FrameEncoder()
        t0 = time.perf_counter()
        for i in range(self.n):
            if self._stop.is_set():
                break
            frame = encoder.encode("DRIVE_CMD", ThetaMRef=0.0, Enable=int(self.mode == "enable"),
                                   FaultReset=int(self.mode == "reset"), SyncTick=i & 0xFFFF)
            remaining = t0 + i / RATE_HZ - time.perf_counter()
            if remaining > 0:
                time.sleep(remaining)
            self.sent[i] = time.time()
            self.bus.send(frame)
        return self.sent


def send_commands(bus: can.BusABC, n: int) -> np.ndarray:
    """Send ``n`` DRIVE_CMD frames at RATE_HZ; returns the wall time [s] each went out."""
    return Commander(bus, n).run()


def cmd_index(frame: can.Message) -> int:
    return int.from_bytes(frame.data[6:8], "little")


def rig_bus(port: int) -> can.BusABC:
    return can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port, fd=False)


@contextmanager
def console_to_rig_bus(nodes: Nodes, port: int) -> Iterator[tuple[can.BusABC, Collector]]:
    """A gateway, the console's bus through it and a collector of the rig bus; the gateway must
    stop cleanly at the end."""
    gateway = start_gateway(nodes)
    listener = rig_bus(port)
    try:
        console = console_bus(port)
        rig = Collector(listener).start()
        try:
            yield console, rig
        finally:
            rig.stop()
            console.shutdown()
    finally:
        assert nodes.stop(gateway) == 0
        listener.shutdown()


@realtime("delays are measured on the wall clock: a stall of the gateway above 0.5 s")
def test_500_hz_through_zenoh_arrive_in_order_after_the_forward_delay(nodes, port, tmp_path):
    n = 10 * RATE_HZ
    with console_to_rig_bus(nodes, port) as (console, rig):
        sent = send_commands(console, n)
        time.sleep(FORWARD_DELAY_S + 1.0)
    got = rig.of(DRIVE_CMD)
    order = [cmd_index(f) for _, f in got]
    assert len(order) == n, f"{n - len(order)} frames lost"
    assert order == list(range(n)), "frames out of order"
    delay = np.array([t for t, _ in got]) - sent
    summary = json.loads((tmp_path / "gateway.json").read_text())
    err = summary["release_error"]["forward"]
    print(f"\n{n} frames: delay p50 {np.median(delay) * 1e3:.2f} ms, min {delay.min() * 1e3:.2f},"
          f" max {delay.max() * 1e3:.2f} ms; gateway release error p50 {err['p50_us']:.0f} us,"
          f" p99 {err['p99_us']:.0f} us, max {err['max_us']:.0f} us;"
          f" can/down one-way p50 {summary['down_latency']['p50_us']:.0f} us")
    assert delay.min() >= FORWARD_DELAY_S - 1e-4, "a frame left before its delay"
    assert abs(np.median(delay) - FORWARD_DELAY_S) < 0.005
    assert delay.max() < FORWARD_DELAY_S + 0.5, "host stalls are ~0.15 s at worst"
    assert summary["down_sequence"]["gaps"] == 0
    assert summary["counts"]["echoes_skipped"] >= n, "its own frames came back and were skipped"
    assert summary["counts"].get("returned", 0) < n / 10, "no DRIVE_CMD echo went up the link"


@realtime("the switch is timed against the ack's wall time to 1 ms")
def test_delay_jump_takes_effect_at_the_acked_moment(nodes, port, tmp_path):
    n = 5 * RATE_HZ
    acks: list[dict] = []
    with console_to_rig_bus(nodes, port) as (console, rig):
        jump = threading.Timer(0.1, lambda: acks.append(hil_fault(port, "delay", "0.8")))
        jump.start()
        sent = send_commands(console, n)
        jump.join(30)
        time.sleep(0.8 + 1.0)
    assert acks and acks[0]["by"] == "gateway" and acks[0]["kind"] == "delay"
    t_ack = acks[0]["t_effective"]
    got = rig.of(DRIVE_CMD)
    assert [cmd_index(f) for _, f in got] == list(range(n))
    rx = np.array([t for t, _ in got])
    delay = rx - sent
    late = delay > (FORWARD_DELAY_S + 0.8) / 2
    switch = int(np.argmax(late))
    print(f"\nack at {t_ack:.3f}; switch at frame {switch} sent {sent[switch] - t_ack:+.4f} s "
          f"from the ack; delays {np.median(delay[~late]):.4f} / {np.median(delay[late]):.4f} s")
    assert 0 < switch < n and np.all(late[switch:]), "one switch from the old to the new delay"
    assert sent[switch - 1] <= t_ack + 1e-3, "a frame sent after the ack kept the old delay"
    assert sent[switch] >= t_ack - 0.3, "the new delay applied long before the ack"
    assert abs(np.median(delay[~late]) - FORWARD_DELAY_S) < 0.005
    assert abs(np.median(delay[late]) - 0.8) < 0.005
    gap = rx[switch] - rx[switch - 1]
    assert 0.3 < gap < 0.55, f"the rig bus is silent for the delay step (0.34 s), saw {gap:.3f}"
    assert "forward delay 0.46 -> 0.8 s" in (tmp_path / "gateway.log").read_text()


@realtime("the watchdog fault is timed from the cut; the test re-arms after a stall's own fault, "
          "four times at most")
def test_link_cut_trips_the_drive_watchdog_and_faults_reach_their_owners(nodes, port, tmp_path):
    """The drive hears no DRIVE_CMD from one forward delay after the cut, for the cut's 0.3 s,
    so it faults WATCHDOG watchdog_s (0.2 s) later; DRIVE_STATUS brings that back via can/up.
    Host stalls above watchdog_s trip the watchdog on their own now and then: an attempt whose
    drive faulted before the cut's effect is re-armed (fault reset, enable) and repeated."""
    gateway = start_gateway(nodes)
    emulator = start_emulator(nodes, 80)
    attempts = []
    try:
        console = console_bus(port)
        up = Collector(console).start()
        # the next 3 DRIVE_CMD the gateway carries (the first ones) go out with a bad CRC
        payload, corrupt_enc, corrupt_cmd = hil_faults(
            port, ("payload", "0.1"), ("corrupt", "0x181", "5"), ("corrupt", "0x101", "3"))
        commander = Commander(console, 80 * RATE_HZ, mode="enable").start()
        session = zenoh.open(session_config([endpoint_of(port)], listen=False,
                                            connect_timeout_s=10))
        try:
            _wait_for_state(up, ENABLED, after=time.time(), timeout_s=10)
            for _ in range(4):
                _arm(up, commander)
                cut = send_fault(session, LinkKeys("bench1"), FaultCommand("link-cut", 0.3), 10)
                fault_at = _wait_for_state(up, FAULT, after=cut.t_effective, timeout_s=5)
                statuses = _statuses(up)
                before = [st for t, st in statuses if t < cut.t_effective]
                first = next(st for t, st in statuses if t == fault_at)
                attempts.append((fault_at - cut.t_effective, before[-1]["State"],
                                 first["FaultCode"]))
                if before[-1]["State"] == ENABLED and fault_at - cut.t_effective > \
                        FORWARD_DELAY_S + WATCHDOG_S - 0.05:
                    break
        finally:
            session.close()
            commander.stop()
            up.stop()
            console.shutdown()
    finally:
        assert nodes.stop(gateway) == 0
        assert nodes.stop(emulator) == 0
    print(f"\nattempts (fault seen after the cut [s], state before, fault code): {attempts}")
    delay_s, state_before, code = attempts[-1]
    assert state_before == ENABLED and code == WATCHDOG
    assert FORWARD_DELAY_S + WATCHDOG_S - 0.05 < delay_s < FORWARD_DELAY_S + 0.3 + 1.0
    assert payload["by"] == "emulator" and payload["rig_t_s"] > 0
    assert cut.by == "gateway" and cut.rig_t_s is not None and cut.rig_t_s > 0, \
        "the gateway's acks carry the rig time too"
    assert corrupt_enc["by"] == "emulator" and corrupt_cmd["by"] == "gateway"
    summary = json.loads((tmp_path / "gateway.json").read_text())
    cuts = len(attempts)
    assert 100 * cuts <= summary["dropped"]["forward"] <= 200 * cuts   # 0.3 s at 500 Hz
    assert summary["dropped"]["return"] > 300 * cuts                   # 0.3 s at 1.5 kHz+
    checker = FrameChecker()
    verdicts = [checker.check(f).verdict for _, f in up.of(message("ENCODER").frame_id)]
    assert verdicts.count("bad_crc") == 5, "the emulator corrupted 5 ENCODER frames"
    rx = json.loads((tmp_path / "emulator.json").read_text())["received"]
    assert rx.get("bad_crc") == 3, "the gateway corrupted 3 DRIVE_CMD frames it carried"


_decoded: dict[int, list[tuple[float, dict]]] = {}


def _statuses(up: Collector) -> list[tuple[float, dict]]:
    """DRIVE_STATUS frames heard so far, decoded (incrementally): [(arrival [s], signals)]."""
    done = _decoded.setdefault(id(up), [])
    for t, f in up.of(DRIVE_STATUS.frame_id)[len(done):]:
        done.append((t, DRIVE_STATUS.decode(f.data, decode_choices=False)))
    return list(done)


def _wait_for_state(up: Collector, state: int, after: float, timeout_s: float) -> float:
    """Arrival time [s] of the first DRIVE_STATUS with ``state`` that came after ``after``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for t, st in _statuses(up):
            if t > after and st["State"] == state:
                return t
        time.sleep(0.05)
    pytest.fail(f"no DRIVE_STATUS State={state} within {timeout_s} s")


def _arm(up: Collector, commander: Commander) -> None:
    """Bring the drive to ENABLED (resetting a fault first) and let it settle there."""
    statuses = _statuses(up)
    if statuses and statuses[-1][1]["State"] == FAULT:
        commander.mode = "reset"
        _wait_for_state(up, DISABLED, after=time.time(), timeout_s=5)
        commander.mode = "enable"
        _wait_for_state(up, ENABLED, after=time.time(), timeout_s=5)
    time.sleep(0.3)


def _interruptible() -> None:
    """In the child before exec: Ctrl-C's default action, which a test run started in the
    background of a shell without job control inherits as ignored (can.logger stops on it)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@realtime("the log must hold 80 % of the SYNCs due in its span (500 Hz on the wall clock)")
def test_can_logger_records_the_remote_rig_to_a_log_that_decodes_with_the_dbc(nodes, port,
                                                                             tmp_path):
    gateway = start_gateway(nodes)
    emulator = start_emulator(nodes, 30)
    log = tmp_path / "rig.log"
    env = {**os.environ, "HIL_LINK_ENDPOINT": endpoint_of(port)}
    try:
        console_bus(port).shutdown()   # the rig is up and its frames come back
        logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "zenoh", "-c",
                                   "hil/bench1", "-f", str(log)], cwd=tmp_path, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  preexec_fn=_interruptible)
        end = time.monotonic() + 20
        while time.monotonic() < end and not (log.exists() and log.stat().st_size > 0):
            time.sleep(0.1)
        time.sleep(2.5)
        logger.send_signal(signal.SIGINT)
        try:
            out, _ = logger.communicate(timeout=20)
        except subprocess.TimeoutExpired:  # never left running: killed, and the test fails
            logger.kill()
            out, _ = logger.communicate()
            pytest.fail(f"can.logger did not stop within 20 s of SIGINT; its output: {out}")
    finally:
        assert nodes.stop(gateway) == 0
        nodes.stop(emulator)
    assert logger.returncode == 0, out
    assert "Connected to ZenohBus" in out
    frames = list(can.LogReader(log))
    db, checker = database(), FrameChecker()
    names = []
    for frame in frames:
        msg = db.get_message_by_frame_id(frame.arbitration_id)
        msg.decode(frame.data)   # raises when a frame does not decode with the DBC
        names.append(msg.name)
    verdicts = [checker.check(f).verdict for f in frames]
    span = frames[-1].timestamp - frames[0].timestamp
    print(f"\n{len(frames)} frames over {span:.2f} s: "
          f"{ {n: names.count(n) for n in sorted(set(names))} }")
    assert {"SYNC", "ENCODER", "GAUGE", "DRIVE_STATUS", "HEARTBEAT_EMULATOR",
            "HEARTBEAT_GATEWAY"} <= set(names)
    assert names.count("SYNC") > 0.8 * RATE_HZ * span
    assert verdicts.count("ok") == len(frames), "every logged frame passes the E2E check"


def answer_late_in_bursts(bus: can.BusABC, seconds: float, burst_ticks: int) -> int:
    """A stalling controller: each SYNC heard through the link is answered with a DRIVE_CMD
    stamped with its tick and carrying it as its set point (ANSWER_RAD_PER_TICK per tick, modulo
    ANSWER_MODULO), but the answers go out in bursts every ``burst_ticks`` SYNCs (the oldest
    ``burst_ticks`` ticks late). Returns the number of answers sent."""
    encoder, queued, sent = FrameEncoder(), [], 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frame = bus.recv(0.1)
        if frame is None or frame.arbitration_id != SYNC_ID:
            continue
        queued.append(int.from_bytes(frame.data[2:6], "little"))
        if len(queued) >= burst_ticks:
            for tick in queued:
                bus.send(encoder.encode("DRIVE_CMD", Enable=1, SyncTick=tick & 0xFFFF,
                                        ThetaMRef=(tick % ANSWER_MODULO) * ANSWER_RAD_PER_TICK))
            sent += len(queued)
            queued.clear()
    return sent


@realtime("95 % of the answers must reach the drive within their lead: a stall above 0.3 s")
def test_a_late_command_is_applied_one_round_trip_after_the_tick_it_answers(nodes, port,
                                                                           tmp_path):
    """link.release_from = stamp (the default): answers sent up to 50 ms late are still applied
    by the drive exactly forward delay + 1 tick after the tick they answer (timed from their
    arrival, they would be 0-25 ticks later than that). Which answer the drive applied is read
    from the set point it applied, so the gateway's restamping is checked, not trusted."""
    round_trip = round(FORWARD_DELAY_S / TS_S) + 1
    gateway = start_gateway(nodes)
    emulator = nodes.start("emulator", "--quiet", "--duration", "14", "--trace",
                           str(tmp_path / "truth.csv"), alive=False)
    try:
        console = console_bus(port)
        try:
            sent = answer_late_in_bursts(console, 8.0, burst_ticks=25)
        finally:
            console.shutdown()
    finally:
        assert nodes.stop(emulator) == 0
        assert nodes.stop(gateway) == 0
    assert sent > 2000
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    enabled = truth["drive_state"] == ENABLED
    answered = np.round(truth["theta_m_ref_applied_rad"] / ANSWER_RAD_PER_TICK).astype(int)
    tick = truth["tick"].astype(int)
    taken = np.nonzero(enabled[1:] & enabled[:-1] & (np.diff(answered) != 0))[0] + 1
    lag = (tick[taken] - answered[taken]) % ANSWER_MODULO
    on_time = np.mean(lag == round_trip)
    print(f"\n{len(taken)} commands taken: lag {np.percentile(lag, [5, 50, 95])} ticks,"
          f" {on_time:.1%} exactly {round_trip}, max {lag.max()}")
    assert len(taken) > 0.9 * sent, "nearly every answer applied, few superseded"
    assert np.median(lag) == round_trip
    assert on_time > 0.95, "the drive holds what the gateway releases early till it is due"
    assert lag.min() == round_trip, "no command applied before its round trip"
    late = (tick[taken] - truth["cmd_due_tick"][taken].astype(int)) % (1 << 16)
    assert np.array_equal(late == 0, lag == round_trip), "the due stamp tells the late ones"
