"""flexhil's pytest plugin (entry point ``pytest11: flexhil``): fixtures to run scenarios in SIL
and over the bus from a user's own tests, and the ``realtime`` marker (DESIGN §6).

May import everything of flexhil; nothing imports it but pytest.
"""
