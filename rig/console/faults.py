"""Fault requests (``hil fault``, the console): parsed against their ranges, sent, acknowledged.

A request is published on ``hil/<rig>/fault/<kind>``; the gateway (link faults) or the emulator
(plant and sensor faults) applies it and answers on ``fault/ack`` with the wall time [s] it took
effect (and the emulator's rig time [s]). Ranges are those of the matching hil.toml keys.
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass
from typing import Any

from protocol.frames import database
from protocol.link import (
    FAULT_KINDS,
    FaultAck,
    FaultCommand,
    LinkKeys,
    direct_callback,
    fault_target,
)
from rig.config import NONNEG, POS, RULES

MAX_CORRUPT_COUNT = 10_000


@dataclass(frozen=True)
class FaultSpec:
    """The value of one fault kind: field name (unit in it), rule, accepted unit suffixes."""

    field: str
    rule: Any
    suffixes: tuple[str, ...] = ()


SPECS: dict[str, FaultSpec] = {
    "delay": FaultSpec("delay_s", RULES["link.forward_delay_s"][1], ("s",)),
    "return-delay": FaultSpec("return_delay_s", RULES["link.return_delay_s"][1], ("s",)),
    "jitter": FaultSpec("jitter_s", RULES["link.jitter_s"][1], ("s",)),
    "loss": FaultSpec("loss", RULES["link.loss"][1]),
    "link-cut": FaultSpec("cut_s", (0.001, 60.0), ("s",)),
    "payload": FaultSpec("payload_kg", RULES["plant.payload_kg"][1], ("kg",)),
    "gauge-offset": FaultSpec("offset_nm", RULES["gauge.offset_nm"][1], ("Nm", "N.m", "N·m")),
    "gauge-drift": FaultSpec("drift_nm_per_s", RULES["gauge.drift_nm_per_s"][1],
                             ("/s", "Nm/s", "N.m/s", "N·m/s")),
    "gauge-noise": FaultSpec("noise_std_nm", RULES["gauge.noise_std_nm"][1], ("Nm", "N.m", "N·m")),
}
_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S*)\s*$")


class FaultValueError(ValueError):
    """A fault value outside its range; the message names the field and the allowed range."""

    def __init__(self, kind: str, field: str, text: str, rule: str) -> None:
        super().__init__(f"fault {kind}: {field} = {text}: {rule}")


class FaultTimeout(RuntimeError):
    """No acknowledgement within the timeout."""


def _rule_text(rule: Any) -> str:
    if rule == POS:
        return "must be > 0"
    if rule == NONNEG:
        return "must be >= 0"
    lo, hi = rule
    return f"must be in [{lo:g}, {hi:g}]"


def _in_rule(value: float, rule: Any) -> bool:
    if rule == POS:
        return value > 0
    if rule == NONNEG:
        return value >= 0
    lo, hi = rule
    return lo <= value <= hi


def parse_fault(kind: str, args: list[str]) -> FaultCommand:
    """The FaultCommand of ``hil fault KIND ARGS...``; raises FaultValueError on a bad value."""
    if kind not in FAULT_KINDS:
        raise FaultValueError(kind, "kind", kind, "must be one of " + ", ".join(FAULT_KINDS))
    if kind == "corrupt":
        return _parse_corrupt(args)
    spec = SPECS[kind]
    if len(args) != 1:
        raise FaultValueError(kind, spec.field, " ".join(args) or "(missing)",
                              f"give one value, {_rule_text(spec.rule)}")
    match = _NUMBER.match(args[0])
    if not match or (match.group(2) and match.group(2) not in spec.suffixes):
        raise FaultValueError(kind, spec.field, args[0],
                              f"not a number; {_rule_text(spec.rule)}")
    value = float(match.group(1))
    if not _in_rule(value, spec.rule):
        raise FaultValueError(kind, spec.field, args[0], _rule_text(spec.rule))
    return FaultCommand(kind, value)


def _parse_corrupt(args: list[str]) -> FaultCommand:
    ids = sorted(m.frame_id for m in database().messages)
    id_rule = "must be a DBC frame id (" + ", ".join(f"0x{i:X}" for i in ids) + ")"
    if len(args) != 2:
        raise FaultValueError("corrupt", "frame_id count", " ".join(args) or "(missing)",
                              "give a frame id and a count, e.g. corrupt 0x181 5")
    try:
        frame_id = int(args[0], 0)
    except ValueError:
        raise FaultValueError("corrupt", "frame_id", args[0], id_rule) from None
    if frame_id not in ids:
        raise FaultValueError("corrupt", "frame_id", args[0], id_rule)
    count_rule = f"must be a whole number in [1, {MAX_CORRUPT_COUNT}]"
    try:
        count = int(args[1], 0)
    except ValueError:
        raise FaultValueError("corrupt", "count", args[1], count_rule) from None
    if not 1 <= count <= MAX_CORRUPT_COUNT:
        raise FaultValueError("corrupt", "count", args[1], count_rule)
    return FaultCommand("corrupt", float(count), frame_id)


def wait_alive(session: Any, key: str, timeout_s: float) -> bool:
    """Poll the liveliness token ``key`` until it is there or ``timeout_s`` [s] passed."""
    end = time.monotonic() + timeout_s
    while True:
        if any(reply.ok for reply in session.liveliness().get(key, timeout=0.5)):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)


def send_fault(session: Any, keys: LinkKeys, cmd: FaultCommand, timeout_s: float) -> FaultAck:
    """Wait until the process owning ``cmd`` is alive, publish ``cmd`` and wait for its ack,
    all within ``timeout_s`` [s]; raises FaultTimeout."""
    end = time.monotonic() + timeout_s
    target = fault_target(cmd.kind, cmd.frame_id)
    hint = "hil gateway" if target == "gateway" else "hil emulator --zenoh"
    if not wait_alive(session, keys.alive(target), timeout_s):
        raise FaultTimeout(f"fault {cmd.kind}: the {target} is not alive (no "
                           f"{keys.alive(target)} within {timeout_s:g} s; is `{hint}` running?)")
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
        session.put(keys.fault(cmd.kind), cmd.encode())
        if not done.wait(max(0.0, end - time.monotonic())):
            raise FaultTimeout(f"fault {cmd.kind}: no ack from the {target} on {keys.fault_ack} "
                               f"within {timeout_s:g} s (is `{hint}` running?)")
    finally:
        subscriber.undeclare()
    return got[0]


def describe(ack: FaultAck) -> str:
    """One line telling what was applied, by whom and when."""
    wall = time.strftime("%H:%M:%S", time.localtime(ack.t_effective))
    millis = int(ack.t_effective % 1 * 1000)
    what = (f"next {ack.value:g} frames 0x{ack.frame_id:X} corrupted" if ack.kind == "corrupt"
            else f"{SPECS[ack.kind].field} = {ack.value:g}")
    rig = f", rig time {ack.rig_t_s:.3f} s" if ack.rig_t_s is not None else ""
    return (f"fault {ack.kind}: {what}, applied by the {ack.by} at {wall}.{millis:03d} "
            f"(t = {ack.t_effective:.6f}{rig})")
