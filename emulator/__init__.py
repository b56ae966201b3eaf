"""The rig emulator: plant physics, sensors, drive state machine, rig clock and node."""
