"""Fuzzing the emulator's frame handling and drive (DESIGN §3): random ids, DLCs and payloads,
DRIVE_CMDs with valid E2E and random set points, repeated and jumping counters, sent over a
python-can virtual bus to an EmulatorNode served tick by tick on a simulated clock. Whatever
comes, nothing raises, every frame is counted once by its class and the motor stays inside the
drive's envelope."""

from __future__ import annotations

import itertools
import time

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.clock import RigClock
from emulator.node import OWN_FRAMES, EmulatorNode
from protocol.frames import message
from protocol.timing import TS_S
from rig import config
from rig.bench.fuzz import DBC_IDS, THETA_REF, VERDICT_OF, bad_crc, drive_cmd, raw_frame, unused_id

CFG = config.load()
DRIVE = CFG["drive"]
OWN_IDS = {message(name).frame_id for name in OWN_FRAMES}
CHANNELS = itertools.count()

set_points = st.floats(THETA_REF.minimum, THETA_REF.maximum)
commands = st.builds(lambda theta, enable, reset, lead, step: ("valid_cmd", theta, enable, reset,
                                                              lead, step),
                     set_points, st.booleans(), st.booleans(), st.integers(-30, 300),
                     st.sampled_from([0, 1, 1, 1, 2, 3, 4, 7]))
randoms = st.builds(lambda frame_id, data: ("random", frame_id, data),
                    st.one_of(st.sampled_from(DBC_IDS), st.integers(0, 0x7FF)),
                    st.binary(max_size=8))
corrupted = st.builds(lambda kind, theta, n: (kind, theta, n),
                      st.sampled_from(["bad_crc", "wrong_length", "unknown_id"]), set_points,
                      st.integers(0, 55))
ticks_of_frames = st.lists(st.lists(st.one_of(commands, randoms, corrupted), max_size=6),
                           min_size=20, max_size=120)


class SimulatedClock:
    """now() for the rig clock, set by the test: ticks are served as fast as the test goes,
    and a frame sent before a tick always arrived before its deadline."""

    def __init__(self) -> None:
        self.t = time.perf_counter() + 3600.0

    def __call__(self) -> float:
        return self.t


def build(spec: tuple, tick: int, counter: int) -> can.Message:
    kind = spec[0]
    if kind == "valid_cmd":
        _, theta, enable, reset, lead, _ = spec
        return drive_cmd(theta, enable, reset, tick + lead, counter)
    if kind == "random":
        return raw_frame(spec[1], spec[2])
    _, theta, n = spec
    valid = drive_cmd(theta, True, False, tick, counter)
    if kind == "bad_crc":
        return bad_crc(valid, n)
    if kind == "wrong_length":
        return raw_frame(valid.arbitration_id, bytes(valid.data[:n % 8]))
    return raw_frame(unused_id(n * 37), bytes(valid.data))


@pytest.fixture
def node_and_fuzzer():
    channel = f"fuzz-{next(CHANNELS)}"
    node_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    fuzz_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    clock = SimulatedClock()
    rig_clock = RigClock(TS_S, CFG["timing"]["late_threshold_s"], 0.0, now=clock)
    yield (lambda: EmulatorNode(CFG, node_bus, clock=rig_clock)), fuzz_bus, clock
    node_bus.shutdown()
    fuzz_bus.shutdown()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(ticks_of_frames)
def test_fuzzed_frames_are_counted_by_class_and_the_motor_stays_in_the_envelope(
        node_and_fuzzer, batches: list[list[tuple]]) -> None:
    make_node, fuzz_bus, clock = node_and_fuzzer
    node = make_node()
    while fuzz_bus.recv(0.0) is not None:
        pass  # the frames of the examples before
    node.start()
    made: dict[str, int] = {}
    counter, heard, applied = 0, 0, []
    for tick, batch in enumerate(batches):
        for spec in batch:
            if spec[0] == "valid_cmd":
                counter += spec[5]
            frame = build(spec, tick, counter)
            fuzz_bus.send(frame)
            heard += frame.arbitration_id not in OWN_IDS
            made[spec[0]] = made.get(spec[0], 0) + 1
        clock.t = node.clock.deadline(tick)
        assert node.clock.wait() == tick
        node.serve(tick)
        applied.append((node.drive.set_point_rad, node.plant.theta_m))
    counts = node.checker.counts
    assert sum(counts.values()) == heard, "every frame heard is counted once"
    for kind, verdict in VERDICT_OF.items():
        assert counts.get(verdict, 0) >= made.get(kind, 0), (kind, counts, made)
    assert counts.get("ok", 0) + counts.get("lost", 0) >= node.drive.envelope.implausible
    assert node.rx_dropped == (node.checker.dropped + node._commands.too_early
                               + node.drive.envelope.implausible)
    for set_point, theta_m in applied:
        assert abs(set_point) <= DRIVE["travel_rad"]
        assert abs(theta_m) <= DRIVE["travel_rad"] + DRIVE["following_error_rad"]
