"""Controllers under test that are not flexhil's own: a Python controller (``fixed_smith``) and
an external bus node (``external_node``), for the controller.kind tests."""
