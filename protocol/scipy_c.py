"""scipy's C kernels without its subpackages' ``__init__``: :func:`extension` loads one by file,
and :func:`expm` is scipy.linalg.expm around its own kernels. Importing scipy.linalg costs every
process 0.26 s (scipy's array-API layer clones numpy's submodules) for one function of the plant
and the predictor's model; the filters of controller.dsp come the same way. Checked bit for bit
against scipy in tests/controller/test_dsp.py.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
from functools import cache
from pathlib import Path
from types import ModuleType

import numpy as np


@cache
def extension(subpackage: str, name: str) -> ModuleType:
    """scipy's C extension ``scipy.<subpackage>.<name>``, loaded from its file without running
    the subpackage's ``__init__``."""
    spec = importlib.util.find_spec("scipy")
    if spec is None or spec.origin is None:
        raise ImportError("scipy is not installed")
    folder = Path(spec.origin).parent / subpackage
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = folder / f"{name}{suffix}"
        if path.is_file():
            full = f"scipy.{subpackage}.{name}"
            loader = importlib.machinery.ExtensionFileLoader(full, str(path))
            ext_spec = importlib.util.spec_from_file_location(full, path, loader=loader)
            if ext_spec is None:
                break
            module = importlib.util.module_from_spec(ext_spec)
            loader.exec_module(module)
            return module
    raise ImportError(f"scipy.{subpackage}.{name}: no extension module in {folder}")


def expm(a) -> np.ndarray:
    """scipy.linalg.expm(a) for a real square 2-D ``a`` (n ≥ 2): its Padé order and scaling
    (pick_pade_structure), its Padé solve (pade_UV_calc) and its squaring, triangular case
    included."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
        raise ValueError(f"expm: a must be a square matrix of size 2 or more, not {a.shape}")
    rows, cols = np.nonzero(a)
    lower, upper = int((rows - cols).max(initial=0)), int((cols - rows).max(initial=0))
    if lower == upper == 0:  # diagonal
        return np.diag(np.exp(np.diag(a)))
    kernels = extension("linalg", "_matfuncs_expm")
    am = np.empty((5, *a.shape))
    am[0] = a
    m, s = kernels.pick_pade_structure(am)
    info = kernels.pade_UV_calc(am, m) if m >= 0 else m
    if info != 0:
        raise RuntimeError(f"expm: scipy's Padé kernels failed (code {info})")
    e = am[0]
    if s and (lower == 0 or upper == 0):  # triangular: the diagonals recomputed at each squaring
        e = _square_triangular(e, a, s, lower == 0)
    else:
        for _ in range(s):
            e = e @ e
    if lower == 0 or upper == 0:
        return np.triu(e) if lower == 0 else np.tril(e)
    return e


def _square_triangular(e: np.ndarray, a: np.ndarray, s: int, upper: bool) -> np.ndarray:
    """scipy.linalg.expm's squaring of a triangular matrix (Al-Mohy and Higham, code fragment
    2.1): exact exponentials on the diagonal and Higham's formula on the first off-diagonal."""
    diag_a = np.diag(a)
    np.einsum("ii->i", e)[:] = np.exp(diag_a * 2 ** (-s))
    off = np.diag(a, k=1 if upper else -1)
    for i in range(s - 1, -1, -1):
        e = e @ e
        np.einsum("ii->i", e)[:] = np.exp(diag_a * 2.0 ** (-i))
        exp_off = _exp_sinch(diag_a * (2.0 ** (-i))) * (off * 2 ** (-i))
        np.einsum("ii->i", e[:-1, 1:] if upper else e[1:, :-1])[:] = exp_off
    return e


def _exp_sinch(x: np.ndarray) -> np.ndarray:
    """Higham's formula (10.42) as scipy computes it."""
    lexp_diff = np.diff(np.exp(x))
    l_diff = np.diff(x)
    mask_z = l_diff == 0.0
    lexp_diff[~mask_z] /= l_diff[~mask_z]
    lexp_diff[mask_z] = np.exp(x[:-1][mask_z])
    return lexp_diff
