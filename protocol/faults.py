"""The one fault registry (DESIGN §4, §5): every fault a run can inject, with the name and unit of
its value, its range, the process that applies it and its scenario event, if it has one.

A fault is requested on ``hil/<rig>/fault/<kind>`` (``hil fault``, the console, a scenario's
``[[events]]``) and applied by its owner: the gateway (link faults), the emulator (plant and
sensor faults) or, for ``corrupt``, whichever of them sends or carries that frame.
``controller-restart`` is a scenario event only: ``hil run`` kills and restarts the controller.
Every check of a fault value goes through :meth:`FaultKind.problem`; the hil.toml keys a fault
changes at run time (``config_key``) take their range from here too (rig.config).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from protocol.errors import InputError
from protocol.frames import database

GATEWAY, EMULATOR, SENDER, RUN = "gateway", "emulator", "sender", "run"
EMULATOR_NODES = frozenset({"RIG_CLOCK", "ENCODER", "GAUGE_AMP", "DRIVE"})
TORQUE = ("Nm", "N.m", "N·m")
_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S*)\s*$")


@dataclass(frozen=True)
class FaultKind:
    """One fault: ``name`` (``hil fault NAME``, key ``fault/NAME``), its value ``field`` (unit in
    the name) within [low, high] (inclusive; ``whole``: a count), the ``owner`` that applies it
    (GATEWAY, EMULATOR, SENDER of the frame, or RUN for ``hil run`` itself), its scenario event
    kind (every kind is scriptable; ``corrupt`` events name their frame), the hil.toml key it
    changes, the unit suffixes the command line accepts after the number, and for users (the
    docs) the value's unit and what the fault does."""

    name: str
    field: str
    low: float
    high: float
    owner: str
    event: str | None = None
    config_key: str | None = None
    suffixes: tuple[str, ...] = ()
    whole: bool = False
    unit: str = ""
    doc: str = ""

    @property
    def rule(self) -> str:
        """The range as a user reads it."""
        if self.whole:
            return f"must be a whole number in [{self.low:g}, {self.high:g}]"
        return f"must be in [{self.low:g}, {self.high:g}]"

    @property
    def command(self) -> bool:
        """True when ``hil fault`` and the console can request it (not a ``hil run`` event)."""
        return self.owner != RUN

    def problem(self, value: float) -> str | None:
        """Why ``value`` cannot be applied (None when it can): out of range, not finite or, for
        a count, not whole."""
        ok = math.isfinite(value) and self.low <= value <= self.high
        if ok and self.whole:
            ok = float(value).is_integer()
        return None if ok else self.rule

    def parse(self, text: str) -> float:
        """The value of ``text``, a number with an optional unit suffix (``0.8s``, ``0.01/s``);
        raises FaultValueError naming the field and its range."""
        match = _NUMBER.match(text)
        if not match or (match.group(2) and match.group(2) not in self.suffixes):
            raise FaultValueError(self.name, self.field, text, f"not a number; {self.rule}")
        value = float(match.group(1))
        if self.problem(value):
            raise FaultValueError(self.name, self.field, text, self.rule)
        return value


class FaultValueError(InputError):
    """A fault value that cannot be applied; names the fault, the field and the allowed range."""

    def __init__(self, kind: str, field: str, text: str, rule: str) -> None:
        super().__init__(f"fault {kind}: {field} = {text}: {rule}")


KINDS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("delay", "delay_s", 0.0, 5.0, GATEWAY, "delay", "link.forward_delay_s", ("s",),
              unit="s", doc="the forward (console -> rig) link delay from then on"),
    FaultKind("return-delay", "return_delay_s", 0.0, 5.0, GATEWAY, "return_delay",
              "link.return_delay_s", ("s",), unit="s",
              doc="the return (rig -> console) link delay from then on"),
    FaultKind("link-cut", "cut_s", 0.001, 60.0, GATEWAY, "link_cut", None, ("s",), unit="s",
              doc="both directions of the link lose every frame for this long"),
    FaultKind("jitter", "jitter_s", 0.0, 0.5, GATEWAY, "jitter", "link.jitter_s", ("s",),
              unit="s", doc="uniform jitter amplitude of both directions (order kept)"),
    FaultKind("loss", "loss", 0.0, 1.0, GATEWAY, "loss", "link.loss", unit="probability",
              doc="each frame of either direction is lost with this probability"),
    FaultKind("payload", "payload_kg", 0.001, 10.0, EMULATOR, "payload", "plant.payload_kg",
              ("kg",), unit="kg", doc="the tip payload mass from then on"),
    FaultKind("gauge-offset", "offset_nm", -5.0, 5.0, EMULATOR, "gauge_offset", "gauge.offset_nm",
              TORQUE, unit="N·m", doc="the strain gauge's offset from then on"),
    FaultKind("gauge-drift", "drift_nm_per_s", -1.0, 1.0, EMULATOR, "gauge_drift",
              "gauge.drift_nm_per_s", ("/s", *(f"{t}/s" for t in TORQUE)), unit="N·m/s",
              doc="the rate at which the gauge's offset drifts from then on"),
    FaultKind("gauge-noise", "noise_std_nm", 0.0, 1.0, EMULATOR, "gauge_noise",
              "gauge.noise_std_nm", TORQUE, unit="N·m",
              doc="the standard deviation of the gauge's white noise from then on"),
    FaultKind("corrupt", "count", 1, 10_000, SENDER, "corrupt", whole=True, unit="frames",
              doc="the next COUNT frames of one frame id go out with a bad CRC"),
    FaultKind("controller-restart", "down_s", 0.0, 60.0, RUN, "controller_restart", unit="s",
              doc="hil run kills the controller and starts a new one this long after"),
)}
COMMANDS = tuple(name for name, kind in KINDS.items() if kind.command)
"""The kinds ``hil fault`` takes."""
EVENTS = {kind.event: kind for kind in KINDS.values() if kind.event}
"""Scenario event kind -> its fault."""


def owner(name: str, frame_id: int | None = None) -> str:
    """Who applies fault ``name``: GATEWAY, EMULATOR or RUN; ``corrupt`` goes to whichever sends
    or carries frame ``frame_id`` (the emulator for its devices' frames). Raises ValueError for
    an unknown kind, KeyError for a frame id that is not in the DBC."""
    kind = KINDS.get(name)
    if kind is None:
        raise ValueError(f"fault kind {name!r}: must be one of {', '.join(COMMANDS)}")
    if kind.owner != SENDER:
        return kind.owner
    if frame_id is None:
        raise ValueError("corrupt needs a frame id")
    senders = set(database().get_message_by_frame_id(frame_id).senders)
    return EMULATOR if senders & EMULATOR_NODES else GATEWAY


def parse_request(name: str, args: list[str]) -> tuple[float, int | None]:
    """(value, frame id) of ``hil fault NAME ARGS...``; raises FaultValueError."""
    kind = KINDS.get(name)
    if kind is None or not kind.command:
        raise FaultValueError(name, "kind", name, "must be one of " + ", ".join(COMMANDS))
    if name == "corrupt":
        return _parse_corrupt(kind, args)
    if len(args) != 1:
        raise FaultValueError(name, kind.field, " ".join(args) or "(missing)",
                              f"give one value, {kind.rule}")
    return kind.parse(args[0]), None


def _parse_corrupt(kind: FaultKind, args: list[str]) -> tuple[float, int]:
    ids = sorted(m.frame_id for m in database().messages)
    id_rule = "must be a DBC frame id (" + ", ".join(f"0x{i:X}" for i in ids) + ")"
    if len(args) != 2:
        raise FaultValueError(kind.name, "frame_id count", " ".join(args) or "(missing)",
                              "give a frame id and a count, e.g. corrupt 0x181 5")
    try:
        frame_id = int(args[0], 0)
    except ValueError:
        raise FaultValueError(kind.name, "frame_id", args[0], id_rule) from None
    if frame_id not in ids:
        raise FaultValueError(kind.name, "frame_id", args[0], id_rule)
    try:
        count = int(args[1], 0)
    except ValueError:
        raise FaultValueError(kind.name, kind.field, args[1], kind.rule) from None
    if kind.problem(count):
        raise FaultValueError(kind.name, kind.field, args[1], kind.rule)
    return float(count), frame_id
