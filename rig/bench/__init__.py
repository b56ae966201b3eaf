"""Benchmarks run as ``hil bench`` that print figures, with no pass or fail: the rig clock against
python-can's ``send_periodic`` under a full run's load.

May import emulator, protocol, rig.config and rig.process.
"""
