"""``RigUdpBus``: python-can's udp_multicast bus with a leaner receive, dropping a node's own
frames unread.

udp_multicast loops every frame back to every bus on the port, its sender's included; the
emulator hears three of its own for each frame it needs (SYNC, ENCODER, GAUGE against one
DRIVE_CMD a tick), and python-can turns each into a checked Message before the node can skip it,
with a select() before each read: ~45 µs a frame on the rig's small hosts. This bus reads what is
queued without a select() (it waits in one only when nothing is), peeks at the id of each
datagram and drops those in ``skip_ids`` before a Message is built (~12 µs); the rest become
the Messages python-can's receive gives. The wire format is python-can's, unchanged: stock
udp_multicast peers and tools share the bus.

Its socket gets the receive buffer ``bus.receive_buffer_kib`` asks for: the kernel's default
(~208 KiB: 256 datagrams) fills in ~0.1 s of the rig's traffic, so a process the host stalls
for longer than that lost frames (the kernel's UDP RcvbufErrors).
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections.abc import Iterable
from typing import Any

import can
import msgpack
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import unpack_message

ID_KEY = msgpack.packb("arbitration_id")


class RigUdpBus(UdpMulticastBus):
    """udp_multicast whose receive skips the frames with an id in ``skip_ids`` (counted in
    ``skipped``)."""

    def __init__(self, channel: str, port: int, skip_ids: Iterable[int] = (),
                 receive_buffer_bytes: int = 0, **kwargs: Any) -> None:
        super().__init__(channel=channel, port=port, **kwargs)
        self.skip_ids = frozenset(skip_ids)
        self.skipped = 0
        if receive_buffer_bytes:
            grow_receive_buffer(self._multicast._socket, receive_buffer_bytes)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        sock = self._multicast._socket
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            try:  # what is queued first, without a select() for each frame
                data, ancillary, _, _ = sock.recvmsg(
                    self._multicast.max_buffer, self._multicast.received_ancillary_buffer_size,
                    socket.MSG_DONTWAIT)
            except BlockingIOError:
                wait = None if end is None else end - time.monotonic()
                if wait is not None and wait <= 0:
                    return None, False
                if not select.select([sock], [], [], wait)[0]:
                    return None, False
                continue
            except OSError as err:
                raise can.CanOperationError(f"udp_multicast: cannot receive: {err}") from err
            if self.skip_ids and frame_id(data) in self.skip_ids:
                self.skipped += 1
                continue
            return self._message(data, ancillary), False

    def _message(self, data: bytes, ancillary: list[tuple[int, int, bytes]]) -> can.Message | None:
        """The frame python-can's own receive would give for this datagram."""
        mc = self._multicast
        if mc.timestamp_nanosecond and len(ancillary) == 1:
            seconds, nanoseconds = struct.unpack(mc.received_timestamp_struct, ancillary[0][2])
            timestamp = seconds + nanoseconds * 1e-9
        else:
            timestamp = time.time()
        try:
            msg = unpack_message(data, replace={"timestamp": timestamp}, check=True)
        except Exception as err:
            raise can.CanOperationError("could not unpack received message") from err
        return None if msg.is_fd and not self._fd_enabled else msg

    @property
    def _fd_enabled(self) -> bool:
        return self.protocol is can.CanProtocol.CAN_FD


def frame_id(datagram: bytes) -> int | None:
    """The arbitration id of a python-can udp_multicast datagram, read in place (msgpack: the
    key, then a positive fixint or a uint8/16/32), None when it is not there."""
    at = datagram.find(ID_KEY)
    if at < 0 or at + len(ID_KEY) >= len(datagram):
        return None
    at += len(ID_KEY)
    tag = datagram[at]
    if tag < 0x80:
        return tag
    width = {0xCC: 1, 0xCD: 2, 0xCE: 4}.get(tag)
    if width is None or at + 1 + width > len(datagram):
        return None
    return int.from_bytes(datagram[at + 1:at + 1 + width], "big")


def grow_receive_buffer(sock: socket.socket, size_bytes: int) -> None:
    """Ask for a receive buffer of ``size_bytes`` beyond the host's cap where this process may
    (SO_RCVBUFFORCE, CAP_NET_ADMIN), else up to the cap (SO_RCVBUF, net.core.rmem_max)."""
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, size_bytes)
            return
        except OSError:
            continue
