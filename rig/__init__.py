"""The rig around the plant and the controller (DESIGN §2): configuration (``config``: hil.toml),
scenarios (``scenario``), the bundled defaults (``defaults``: hil.toml and scenarios), the
controller under test (``under_test``), what every long-running process shares (``process``),
and in sub-packages by concern: ``link`` (the gateway), ``zenoh_bus`` (the python-can
interface), ``console``, ``runs``, ``records``, ``security``, ``bench``, ``testing`` (the pytest
plugin), ``docs`` (the generated documentation) and ``cli`` (the ``hil`` command).

It holds no algorithm code: the plant is emulator's, the controller controller's, frames, link
payloads, faults and errors protocol's. Nothing below rig imports it.
"""

from protocol.compiled import install as _install_compiled

_install_compiled()
