"""The operator's side of the link (DESIGN §1): the console engine (tip reference on ``ref``,
faults on ``fault/**``, telemetry and liveliness in), the scripted console that plays a scenario,
the interactive terminal view, and fault requests with their acknowledgements (``hil fault``).

May import protocol and rig.scenario.
"""
