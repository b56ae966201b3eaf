"""The ``hil`` command line: one module per subcommand, each with ``register(subparsers)`` (as
cantools' ``subparsers``). A command raises protocol.errors.HilError for what the user must fix;
``main`` alone catches it.

May import everything.
"""

import os

from protocol.numerics import ONE_THREAD

for _name, _value in ONE_THREAD.items():  # before any hil command loads numpy
    os.environ.setdefault(_name, _value)
