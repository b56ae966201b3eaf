"""The controller (DESIGN §2, MATH.md §3-§9): the algebraic estimators, sentinels, fractional
derivative, tuning, Smith predictor and adaptive supervisor on plain numbers, tested offline, and
the controller process (node, drive commanding, delay fits beside the tick loop).

May import protocol; knows nothing of the emulator's internals.
"""

from protocol.compiled import install as _install_compiled

_install_compiled()
