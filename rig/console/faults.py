"""Fault requests from the console side (``hil fault``, the console): sent, acknowledged, told.

A request is published on ``hil/<rig>/fault/<kind>``; its owner (protocol.faults: the gateway
for link faults, the emulator for plant and sensor faults) applies it and answers on
``fault/ack`` with the wall time [s] it took effect (and the emulator's rig time [s]).
"""

from __future__ import annotations

import threading
import time
from typing import Any

from protocol.errors import LinkError
from protocol.faults import GATEWAY, KINDS, owner
from protocol.link import FaultAck, FaultCommand, LinkKeys
from protocol.sessions import direct_callback, wait_alive


class FaultTimeout(LinkError):
    """The owner of a fault is not alive, or did not acknowledge it in time."""


def send_fault(session: Any, keys: LinkKeys, cmd: FaultCommand, timeout_s: float,
               note: str = "", key: str | None = None, target: str | None = None) -> FaultAck:
    """Wait until the process owning ``cmd`` (or ``target``) is alive, publish ``cmd`` (on
    ``key``, default its ``fault/<kind>``) and wait for its ack, all within ``timeout_s`` [s];
    raises FaultTimeout (its message ends with ``note``)."""
    end = time.monotonic() + timeout_s
    target = target or owner(cmd.kind, cmd.frame_id)
    hint = "hil gateway" if target == GATEWAY else "hil emulator --zenoh"
    if not wait_alive(session, keys.alive(target), timeout_s):
        raise FaultTimeout(f"fault {cmd.kind}: the {target} is not alive (no "
                           f"{keys.alive(target)} within {timeout_s:g} s; is `{hint}` "
                           f"running?){note}")
    done = threading.Event()
    got: list[FaultAck] = []

    def on_ack(sample: Any) -> None:
        try:
            ack = FaultAck.decode(sample.payload.to_bytes())
        except ValueError:
            return
        if ack.request_id == cmd.request_id and not got:
            got.append(ack)
            done.set()

    subscriber = session.declare_subscriber(keys.fault_ack, direct_callback(on_ack))
    try:
        session.put(key or keys.fault(cmd.kind), cmd.encode())
        if not done.wait(max(0.0, end - time.monotonic())):
            raise FaultTimeout(f"fault {cmd.kind}: no ack from the {target} on {keys.fault_ack} "
                               f"within {timeout_s:g} s (is `{hint}` running?){note}")
    finally:
        subscriber.undeclare()
    return got[0]


def describe(ack: FaultAck) -> str:
    """One line telling what was applied, by whom and when."""
    wall = time.strftime("%H:%M:%S", time.localtime(ack.t_effective))
    millis = int(ack.t_effective % 1 * 1000)
    what = (f"next {ack.value:g} frames 0x{ack.frame_id:X} corrupted" if ack.kind == "corrupt"
            else f"{KINDS[ack.kind].field} = {ack.value:g}")
    rig = f", rig time {ack.rig_t_s:.3f} s" if ack.rig_t_s is not None else ""
    return (f"fault {ack.kind}: {what}, applied by the {ack.by} at {wall}.{millis:03d} "
            f"(t = {ack.t_effective:.6f}{rig})")
