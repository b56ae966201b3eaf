"""The rig emulator (DESIGN §2): plant physics, sensors, the drive state machine and its set-point
queue, plant and sensor faults, the 2 ms rig clock, and the emulator process (node, Zenoh fault
listener). The physics and the drive run on plain numbers, so the SIL loop uses them as they are.

May import protocol; knows nothing of the controller.
"""

from protocol.compiled import install as _install_compiled

_install_compiled()
