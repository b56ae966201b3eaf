"""The rig end of the operator link (DESIGN §4): the gateway between the rig's CAN bus and Zenoh,
its two delay lines (forward: ``can/down`` to the rig bus, a playout buffer; return: the rig bus to
``can/up``), the rig clock as the gateway learns it from the SYNCs, the ``can.Listener`` sinks the
rig bus feeds, the echo filter, the link faults and the link's timing figures.

May import protocol and rig.records (the bus log); not the console, the runs or the CLI.
"""
