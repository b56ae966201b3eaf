"""CAN protocol of the rig: the DBC, frame codecs, E2E protection and timing constants."""
