"""python-can interface ``zenoh``: the rig's CAN bus reached over the Zenoh link (DESIGN §1, §4)."""

from rig.zenoh_bus.bus import ZenohBus, open_link_bus

__all__ = ["ZenohBus", "open_link_bus"]
