"""What every flexhil process shares and nothing else: the DBC (the single source of frames and
signals) with its codecs and E2E protection, timing constants, the Zenoh link's keys, payloads,
endpoints, sessions and security settings, the fault registry, the error types, and the loader of
the compiled per-tick modules (``compiled``).

Imports nothing of flexhil's other packages.
"""

from protocol.mf4 import defer as _defer_mf4
from protocol.numerics import pin as _pin_numerics

_pin_numerics()  # before any flexhil module loads numpy: the same numerics on every host
_defer_mf4()  # before python-can loads: asammdf only when an MF4 log is used
