"""The generated blocks of ``docs/controller-under-test.md``: the frames and signals of the DBC
(protocol/flexhil.dbc, through cantools), the timing constants (protocol.timing) and the hil.toml
keys the contract depends on, and the E2E protection with worked example frames computed by
protocol.frames and protocol.e2e. The prose between the blocks is written by hand in the file."""

from __future__ import annotations

import inspect

from cantools.database.can import Message, Signal

from controller.core import ControllerCore
from controller.under_test import LOCKS
from protocol import e2e
from protocol.frames import FrameChecker, Layout, database, message
from protocol.timing import DRIVE_STATUS_PERIOD_S, HEARTBEAT_PERIOD_S, TS_S
from rig.console.engine import REF_PERIOD_S
from rig.defaults import CONFIG
from rig.docs.markdown import config_rows, number, table

CONTROLLER = "CONTROLLER"
KEYS = ("controller.kind", "controller.factory", "controller.external_wait_s", "rig.name",
        "bus.interface", "bus.channel", "bus.port", "link.endpoint", "link.security.mode",
        "timing.watchdog_s", "timing.set_point_max_lead_s", "link.release_from",
        "link.stamp_max_age_s", "link.playout_lead_s", "link.forward_delay_s",
        "link.return_delay_s", "drive.travel_rad", "drive.rate_limit_rad_s",
        "drive.implausible_fault_count", "drive.following_error_rad")
"""The hil.toml keys an external controller's behaviour is judged against."""

E2E_CODE = '''\
def crc8(data: bytes) -> int:
    """CRC-8, polynomial 0x1D (SAE J1850), MSB first, register starting at 0x00, no final XOR."""
    crc = 0x00
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def protect(frame_id: int, data: bytearray, counter: int) -> None:
    """E2E profile 1, DATAID_BOTH, data ID = the CAN id: the alive counter (0..14) in bits 8-11,
    then byte 0 = CRC over the id's low byte, its high byte and data bytes 1..7."""
    data[1] = (data[1] & 0xF0) | (counter % 15)
    data[0] = crc8(bytes([frame_id & 0xFF, frame_id >> 8]) + bytes(data[1:]))


def crc_ok(frame_id: int, data: bytes) -> bool:
    """The CRC matches, and the alive counter is not 15 (profile 1 reserves it)."""
    return (data[1] & 0x0F) != 15 and \
        data[0] == crc8(bytes([frame_id & 0xFF, frame_id >> 8]) + bytes(data[1:]))
'''
"""The E2E protection in plain Python (tests/rig/test_docs.py checks it against protocol.e2e)."""

EXAMPLES = (("DRIVE_CMD", 3, {"ThetaMRef": 0.5, "Enable": 1, "FaultReset": 0, "SyncTick": 1234}),
            ("HEARTBEAT_CONTROLLER", 0, {"NodeState": 1, "UptimeMs": 100}))
"""The worked example frames: (frame, alive counter, signals)."""


def blocks() -> dict[str, str]:
    """Each generated block of docs/controller-under-test.md by name."""
    return {"telemetry": telemetry(), "frames": frames(), "signals": signals(),
            "timing": timing(), "keys": keys(), "e2e": protection()}


def telemetry() -> str:
    """The telemetry keys a Python controller may report (those flexhil's controller records)."""
    locks = {flag: (kind, values) for kind, *values in LOCKS for flag in (f"{kind}_locked",)}
    rows = []
    for name in ControllerCore.TRACE_FIELDS:
        lock = locks.get(name)
        role = (f"its rise is a lock of {lock[0]}, with the values of "
                f"{' and '.join(f'`{v}`' for v in lock[1])} at the next step"
                if lock else "recorded in the trace")
        rows.append((f"`{name}`", role))
    return ("Telemetry keys a Python controller may report (the fields flexhil's controller "
            "records each step; other keys are only published, on "
            "`hil/<rig>/telemetry/controller`):\n\n"
            + table(("key", "use"), rows))


def _role(msg: Message) -> str:
    if CONTROLLER in msg.senders:
        return "**sends**"
    return "receives" if CONTROLLER in msg.receivers else "–"


def _ms(period_s: float) -> str:
    return f"{period_s * 1000:g} ms"


def frames() -> str:
    rows = [(f"`{m.name}`", f"0x{m.frame_id:03X} ({m.frame_id})", ", ".join(m.senders),
             m.length, _ms(m.cycle_time / 1000), _role(m), m.comment or "")
            for m in sorted(database().messages, key=lambda m: m.frame_id)]
    return table(("frame", "id", "sent by", "DLC", "period", "the controller", "DBC comment"),
                 rows)


def _signal_row(sig: Signal) -> tuple[str, ...]:
    values = ", ".join(f"{raw} {name}" for raw, name in (sig.choices or {}).items())
    last = sig.start + sig.length - 1
    bits = str(sig.start) if sig.length == 1 else f"{sig.start}..{last}"
    return (f"`{sig.name}`", bits, "signed" if sig.is_signed else "unsigned", number(sig.scale),
            number(sig.offset), f"[{number(sig.minimum)}, {number(sig.maximum)}]",
            sig.unit or "–",
            values or "–", sig.comment or "")


def signals() -> str:
    header = ("signal", "bits", "raw", "scale", "offset", "range", "unit", "values", "comment")
    parts = []
    for msg in sorted(database().messages, key=lambda m: m.frame_id):
        parts.append(f"#### `{msg.name}` (0x{msg.frame_id:03X}, {msg.length} bytes)\n\n"
                     + table(header, (_signal_row(sig) for sig in msg.signals)))
    return ("Little-endian (Intel) integer signals; bit 0 is the least significant bit of byte "
            "0; value = raw · scale + offset.\n\n" + "\n\n".join(parts))


def timing() -> str:
    max_delta = inspect.signature(FrameChecker).parameters["max_delta"].default
    rows = [("rig tick Ts (SYNC, ENCODER, GAUGE, DRIVE_CMD period)", _ms(TS_S)),
            ("DRIVE_STATUS period", _ms(DRIVE_STATUS_PERIOD_S)),
            ("HEARTBEAT_* period (HEARTBEAT_CONTROLLER too)", _ms(HEARTBEAT_PERIOD_S)),
            ("alive counter range (wraps 14 -> 0)", f"0..{e2e.COUNTER_MODULO - 1}"),
            ("largest counter step a receiver accepts (frames lost in between)", max_delta),
            ("operator reference period on `hil/<rig>/ref` (scenario playback)",
             _ms(REF_PERIOD_S))]
    return table(("what", "value"), rows)


def keys() -> str:
    return table(("key", "type", "allowed", "default", "meaning"), config_rows(CONFIG, KEYS))


def _hex(data: bytes) -> str:
    return " ".join(f"{b:02X}" for b in data)


def _raw(msg: Message, name: str, value: float) -> int:
    sig = msg.get_signal_by_name(name)
    return round((value - sig.offset) / sig.scale)


def example(name: str, counter: int, values: dict[str, float]) -> str:
    """A worked example: one frame's signals, its bytes before and after protection."""
    msg = message(name)
    fid = msg.frame_id
    data = Layout.of(fid).encode({sig.name: 0 for sig in msg.signals} | values)
    before = bytes(data)
    e2e.protect(data, fid, counter)
    crc_input = bytes([fid & 0xFF, fid >> 8]) + bytes(data[1:])
    raw = ", ".join(f"{k} = {v:g} (raw {_raw(msg, k, v)})" for k, v in values.items())
    return "\n".join([
        f"**{name}** (id 0x{fid:03X}), alive counter {counter}: {raw}.", "",
        f"- signals packed, Crc and Counter 0: `{_hex(before)}`",
        f"- counter {counter} into bits 8-11: byte 1 = `{data[1]:02X}`",
        f"- CRC input (id low byte, id high byte, bytes 1..7): `{_hex(crc_input)}`, "
        f"CRC = `{data[0]:02X}`",
        f"- the frame: `{_hex(data)}`; in candump form `{fid:03X}#{bytes(data).hex().upper()}`"])


def protection() -> str:
    worked = "\n\n".join(example(name, counter, values) for name, counter, values in EXAMPLES)
    return f"```python\n{E2E_CODE}```\n\n{worked}"
