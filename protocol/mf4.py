"""python-can without asammdf until an MF4 log is used.

``import can`` imports ``can.io.mf4``, which imports asammdf (and with it pandas) whenever it is
installed: 0.8 s in every flexhil process that starts, for the one format only an ``.mf4`` bus log
or CAN log reader needs. :func:`defer` (run by the ``protocol`` package, before python-can loads)
makes asammdf unimportable for ``can.io.mf4`` alone, which then loads as if asammdf were absent;
:func:`enable` imports it and runs ``can.io.mf4`` again, in the same module namespace, so that
its reader and writer classes, wherever python-can holds them, find asammdf from then on.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from typing import Any

MODULE = "can.io.mf4"
PACKAGE = "asammdf"
_SEARCH_FRAMES = 40  # how far up the import of asammdf is searched for can.io.mf4's own frame


class _Deferred(importlib.abc.MetaPathFinder):
    """Refuses ``import asammdf`` while ``can.io.mf4`` itself asks for it (until :func:`enable`);
    any other importer gets it as usual."""

    active = True

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> None:
        if self.active and name == PACKAGE and _asked_by(MODULE):
            raise ModuleNotFoundError(f"{PACKAGE} deferred until an MF4 log is used", name=name)
        return None


def _asked_by(module: str) -> bool:
    frame = sys._getframe(1)
    for _ in range(_SEARCH_FRAMES):
        if frame is None:
            return False
        if frame.f_globals.get("__name__") == module:
            return True
        frame = frame.f_back
    return False


_FINDER = _Deferred()


def defer() -> None:
    """Install the finder, unless python-can or asammdf is loaded already (nothing to gain)."""
    if MODULE in sys.modules or PACKAGE in sys.modules or _FINDER in sys.meta_path:
        return
    sys.meta_path.insert(0, _FINDER)


def available() -> bool:
    """asammdf is installed (deferred or not)."""
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE] is not None
    return importlib.util.find_spec(PACKAGE) is not None


def enable() -> bool:
    """Make python-can's MF4 reader and writer work (False: asammdf is not installed)."""
    _FINDER.active = False
    if not available():
        return False
    mf4 = sys.modules.get(MODULE)
    if mf4 is not None and getattr(mf4, PACKAGE, None) is None:
        importlib.reload(mf4)
    return True
