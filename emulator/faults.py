"""Plant and sensor faults of the emulated rig (the protocol.faults kinds the emulator owns), on
plain objects: the same code serves the emulator process and the SIL loop."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from emulator.plant import FlexibleLinkPlant
from emulator.sensors import GaugeAmplifier
from protocol.faults import EMULATOR, SENDER, owner
from protocol.faults import KINDS as FAULTS

Applier = Callable[[FlexibleLinkPlant, GaugeAmplifier, float], None]


def _payload(plant: FlexibleLinkPlant, gauge: GaugeAmplifier, kg: float) -> None:
    plant.set_payload(kg)


def _offset(plant: FlexibleLinkPlant, gauge: GaugeAmplifier, nm: float) -> None:
    gauge.offset_nm = nm


def _drift(plant: FlexibleLinkPlant, gauge: GaugeAmplifier, nm_per_s: float) -> None:
    gauge.drift_nm_per_s = nm_per_s


def _noise(plant: FlexibleLinkPlant, gauge: GaugeAmplifier, std_nm: float) -> None:
    gauge.noise_std_nm = std_nm


APPLIERS: dict[str, Applier] = {"payload": _payload, "gauge-offset": _offset,
                                "gauge-drift": _drift, "gauge-noise": _noise}
"""Plant and sensor fault kind -> what it changes: tip mass [kg], gauge offset [N·m], its drift
[N·m/s], its noise std [N·m]."""


def apply_plant_fault(plant: FlexibleLinkPlant, gauge: GaugeAmplifier, kind: str,
                      value: float) -> None:
    """Apply plant or sensor fault ``kind`` (APPLIERS) with ``value`` in its unit, now."""
    APPLIERS[kind](plant, gauge, value)


@dataclass(frozen=True)
class Fault:
    """A plant or sensor fault for the emulator: a kind of protocol.faults it owns, its value in
    the kind's unit and, for ``corrupt``, the frame id.

    payload [kg], gauge-offset [N·m], gauge-drift [N·m/s], gauge-noise [N·m std],
    corrupt: the next ``value`` frames of ``frame_id`` go out with a bad CRC.
    """

    kind: str
    value: float
    frame_id: int | None = None

    def problem(self) -> str | None:
        """Why the emulator cannot apply this fault (None when it can)."""
        kind = FAULTS.get(self.kind)
        if kind is None or kind.owner not in (EMULATOR, SENDER):
            return f"fault kind {self.kind!r}: not the emulator's"
        if self.kind == "corrupt" and (self.frame_id is None
                                       or owner("corrupt", self.frame_id) != EMULATOR):
            return f"corrupt: frame id {self.frame_id} is not sent by the emulated devices"
        why = kind.problem(self.value)
        return None if why is None else f"{kind.field} = {self.value:g}: {why}"
