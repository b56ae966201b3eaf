"""Opening the rig's CAN bus from the [bus] section of hil.toml (DESIGN.md §3).

udp_multicast (default, multi-process without kernel CAN; buses are separated only by *port*, and a
bus hears its own frames: protocol.udpbus drops the ids a node names as its own unread),
socketcan (e.g. vcan0) or virtual (one process). Nodes that hear their own frames skip the ids
they send (see ``OwnEchoFilter``).
"""

from __future__ import annotations

import errno
import gc
import logging
import os
from collections.abc import Iterable
from typing import Any

import can

from protocol.errors import LinkError
from protocol.udpbus import RigUdpBus

NO_ROUTE = (errno.ENODEV, errno.ENETUNREACH, errno.EADDRNOTAVAIL)


def open_bus(bus_cfg: dict[str, Any], own_ids: Iterable[int] = ()) -> can.BusABC:
    """A python-can bus for ``bus_cfg`` = {interface, channel, port, receive_buffer_kib, ...};
    raises LinkError
    (one line, with what to do where it is known) when the backend cannot open it. ``own_ids``:
    the ids only this node sends, which a udp_multicast bus then drops unread when they loop
    back (protocol.udpbus); a node still filters its echoes itself (``OwnEchoFilter``), for the
    other interfaces."""
    interface = bus_cfg["interface"]
    channel = bus_cfg["channel"]
    quiet = logging.getLogger("can.bus")  # the half-built bus's "not properly shut down"
    was_disabled, quiet.disabled = quiet.disabled, True
    try:
        try:
            return _open(interface, channel, bus_cfg, own_ids)
        except (can.CanError, OSError) as err:
            hint = _hint(interface, channel, err)
            message = f"bus: cannot open {interface} {channel}: {err}{hint}"
        gc.collect()  # the half-built bus goes while its warning is off
    finally:
        quiet.disabled = was_disabled
    raise LinkError(message)


def _open(interface: str, channel: str, bus_cfg: dict[str, Any],
          own_ids: Iterable[int]) -> can.BusABC:
    if interface == "udp_multicast":
        return RigUdpBus(channel=channel, port=bus_cfg["port"], skip_ids=own_ids, fd=False,
                         receive_buffer_bytes=bus_cfg["receive_buffer_kib"] * 1024)
    if interface == "socketcan":
        return can.Bus(interface="socketcan", channel=channel)
    if interface == "virtual":
        return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    raise ValueError(f"bus.interface = {interface!r}: must be udp_multicast, socketcan or virtual")


def _hint(interface: str, channel: str, err: BaseException) -> str:
    """What to do about a udp_multicast bus the host has no multicast route for."""
    cause = err.__cause__ or err.__context__ or err
    if interface != "udp_multicast" or getattr(cause, "errno", None) not in NO_ROUTE:
        return ""
    ipv6 = ":" in channel
    route = "ip -6 route add ff00::/8 dev lo" if ipv6 else "ip route add 224.0.0.0/4 dev lo"
    return (f" ({cause.strerror}): this host has no multicast route; the rig's processes share "
            f"the bus on the loopback interface lo: `{route}` (as root) adds it")


def bus_from_env(bus_cfg: dict[str, Any], var: str = "HIL_BUS") -> dict[str, Any]:
    """``bus_cfg`` overridden by ``$HIL_BUS`` = ``interface[:channel]`` (e.g. socketcan:vcan0)."""
    spec = os.environ.get(var)
    if not spec:
        return dict(bus_cfg)
    interface, _, channel = spec.partition(":")
    return {**bus_cfg, "interface": interface, "channel": channel or bus_cfg["channel"]}


class OwnEchoFilter:
    """Recognises the frames a node sent itself (udp_multicast loops them back)."""

    def __init__(self, own_ids: set[int]) -> None:
        self.own_ids = frozenset(own_ids)

    def is_echo(self, frame: can.Message) -> bool:
        return frame.arbitration_id in self.own_ids
