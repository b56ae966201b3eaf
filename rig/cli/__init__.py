"""The ``hil`` command line: one module per subcommand, each with ``register(subparsers)`` (as
cantools' ``subparsers``). A command raises protocol.errors.HilError for what the user must fix;
``main`` alone catches it.

May import everything.
"""
