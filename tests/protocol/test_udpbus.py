"""RigUdpBus against python-can's own udp_multicast bus on one port: the same frames received
(the node's own ids dropped unread), and the ids read in place from any datagram."""

from __future__ import annotations

import socket
import time

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message
from hypothesis import given
from hypothesis import strategies as st

from protocol.bus import open_bus
from protocol.udpbus import frame_id
from rig import config
from rig.testing.setup import free_port

GROUP = "239.74.163.2"
FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc", "data",
          "is_fd", "channel")


@given(st.integers(0, 0x7FF) | st.integers(0x800, 0x1FFFFFFF), st.binary(max_size=8),
       st.floats(0, 2e9))
def test_frame_id_is_read_from_any_datagram(arbitration_id, data, timestamp):
    msg = can.Message(timestamp=timestamp, arbitration_id=arbitration_id, data=data,
                      is_extended_id=arbitration_id > 0x7FF)
    assert frame_id(pack_message(msg)) == arbitration_id


@pytest.mark.parametrize("datagram", [b"", b"\x80", b"\xaearbitration_id", b"\x81\xa1x\x01"])
def test_frame_id_of_what_is_no_frame_is_none(datagram):
    assert frame_id(datagram) is None


@pytest.fixture
def buses():
    cfg = {"interface": "udp_multicast", "channel": GROUP, "port": free_port(socket.SOCK_DGRAM),
           "receive_buffer_kib": 0}
    node = open_bus(cfg, own_ids={0x080, 0x181})
    stock = can.Bus(interface="udp_multicast", channel=GROUP, port=cfg["port"], fd=False)
    yield node, stock
    node.shutdown()
    stock.shutdown()


def _received(bus: can.BusABC, wait_s: float = 0.3) -> list[can.Message]:
    out, end = [], time.monotonic() + wait_s
    while (msg := bus.recv(max(0.0, end - time.monotonic()))) is not None:
        out.append(msg)
    return out


def test_own_ids_are_dropped_and_the_rest_received_as_python_can_does(buses):
    node, stock = buses
    sent = [can.Message(arbitration_id=i, data=bytes([i % 256] * (i % 9)), is_extended_id=False)
            for i in (0x080, 0x101, 0x181, 0x182, 0x701)]
    for msg in sent:
        node.send(msg)
    mine, theirs = _received(node), _received(stock)
    assert [m.arbitration_id for m in theirs] == [0x080, 0x101, 0x181, 0x182, 0x701]
    assert [m.arbitration_id for m in mine] == [0x101, 0x182, 0x701]
    assert node.skipped == 2
    by_id = {m.arbitration_id: m for m in theirs}
    for msg in mine:
        assert {f: getattr(msg, f) for f in FIELDS} == {
            f: getattr(by_id[msg.arbitration_id], f) for f in FIELDS}
        assert msg.timestamp == pytest.approx(by_id[msg.arbitration_id].timestamp, abs=0.05)
        assert abs(msg.timestamp - time.time()) < 5  # the kernel's receive time, wall clock


def test_a_wait_returns_at_its_timeout_when_only_own_frames_come(buses):
    node, stock = buses
    for _ in range(5):
        node.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))
    assert node.recv(0.2) is None
    assert node.skipped == 5
    stock.send(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False))
    got = node.recv(1.0)
    assert got is not None and got.arbitration_id == 0x101


STALLED_FRAMES = 2000
"""~0.9 s of the rig bus's traffic (three sensor frames and a command each 2 ms)."""


def test_what_comes_while_a_node_stalls_waits_in_its_receive_buffer():
    """The default config's buffer keeps the frames sent while a node does not read (a host
    stall); the kernel's default one keeps only the first 256 or so."""
    port = free_port(socket.SOCK_DGRAM)
    cfg = {**config.load()["bus"], "channel": GROUP, "port": port}
    stalled, small, sender = open_bus(cfg), open_bus({**cfg, "receive_buffer_kib": 0}), \
        open_bus({**cfg, "receive_buffer_kib": 0})
    try:
        for k in range(STALLED_FRAMES):
            sender.send(can.Message(arbitration_id=0x181, data=k.to_bytes(8, "big"),
                                    is_extended_id=False))
        kept = [int.from_bytes(m.data, "big") for m in _received(stalled, 1.0)]
        kept_small = len(_received(small, 1.0))
        granted = stalled._multicast._socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        for bus in (stalled, small, sender):
            bus.shutdown()
    assert kept == list(range(STALLED_FRAMES)), (len(kept), f"receive buffer {granted} B")
    assert kept_small < STALLED_FRAMES / 2
