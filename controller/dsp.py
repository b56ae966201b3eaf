"""The filters, the SOS design and the root finder the controller needs from scipy, without
importing scipy.signal or scipy.optimize: each process would pay 1.2-1.7 s (scipy.signal builds
its array-API wrappers from ~800 docstrings) and 0.7 s at start-up for three functions.

``lfilter`` and ``sosfilt`` call scipy's own C filters (the extension modules beside
scipy.signal, loaded by file), so their results are scipy's to the last bit; ``zpk2sos`` and
``brentq`` are scipy's algorithms for the cases used here (real roots; a bracketed scalar root),
checked bit for bit against scipy in tests/controller/test_dsp.py (and protocol.scipy_c's expm).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from protocol.scipy_c import extension

BRENTQ_MAXITER = 100
"""scipy.optimize.brentq's default iteration limit."""
BRENTQ_RTOL_MIN = 4 * float(np.finfo(float).eps)
"""The smallest relative tolerance brentq accepts (scipy's limit)."""


def lfilter(b, a, x, zi=None):
    """scipy.signal.lfilter(b, a, x[, zi]) for a 1-D ``x`` and a recursive filter (len(a) ≥ 2):
    the output, and the final state too when ``zi`` is given."""
    b, a = np.atleast_1d(b), np.atleast_1d(a)
    if b.ndim != 1 or a.ndim != 1 or b.size == 0 or a.size < 2:
        raise ValueError("lfilter: b must be a non-empty 1-D array and a a 1-D array of "
                         "length 2 or more")
    linear_filter = extension("signal", "_sigtools")._linear_filter
    x = np.asarray(x)
    if zi is None:
        return linear_filter(b, a, x, -1)
    return linear_filter(b, a, x, -1, np.asarray(zi))


def sosfilt(sos: np.ndarray, x, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scipy.signal.sosfilt(sos, x, zi=zi) for a float 1-D ``x``: (output, final state (n, 2))."""
    sos = np.asarray(sos, dtype=float)
    if sos.ndim != 2 or sos.shape[1] != 6:
        raise ValueError(f"sosfilt: sos must have shape (n, 6), not {sos.shape}")
    n_sections = sos.shape[0]
    y = np.array(np.asarray(x, dtype=float).reshape(1, -1), dtype=float, order="C")
    state = np.array(np.asarray(zi, dtype=float), order="C")
    if state.shape != (n_sections, 2):
        raise ValueError(f"sosfilt: zi must have shape ({n_sections}, 2), not {state.shape}")
    state = state.reshape(1, n_sections, 2)
    extension("signal", "_sosfilt")._sosfilt(sos, y, state)
    return y[0], state[0]


def zpk2sos(z, p, k: float) -> np.ndarray:
    """scipy.signal.zpk2sos(z, p, k, pairing="nearest") of a digital filter with real zeros and
    poles: (n, 6) sections [b0 b1 b2 1 a1 a2], the poles nearest the unit circle last, each
    paired with its nearest zeros, the gain in the first."""
    zeros, poles = np.atleast_1d(z), np.atleast_1d(p)
    if np.iscomplexobj(zeros) or np.iscomplexobj(poles):
        raise ValueError("zpk2sos: complex zeros or poles are not supported")
    size = max(len(zeros), len(poles))
    size += size % 2  # "nearest" pairs an odd count with a pole and a zero at the origin
    zeros = np.sort(np.concatenate((zeros.astype(float), np.zeros(size - len(zeros)))))
    poles = np.sort(np.concatenate((poles.astype(float), np.zeros(size - len(poles)))))
    sos = np.zeros((size // 2, 6))
    for si in range(size // 2 - 1, -1, -1):
        p1, poles = _take(poles, int(np.argmin(np.abs(1 - np.abs(poles)))))
        p2, poles = _take(poles, int(np.argmin(np.abs(1 - np.abs(poles)))))
        z1, zeros = _take(zeros, _nearest(zeros, p1))
        z2, zeros = _take(zeros, _nearest(zeros, p1))
        sos[si, :3] = np.convolve([1.0, -z1], [1.0, -z2])
        sos[si, 3:] = np.convolve([1.0, -p1], [1.0, -p2])
    sos[0, :3] *= k
    return sos


def _take(values: np.ndarray, index: int) -> tuple[float, np.ndarray]:
    return float(values[index]), np.delete(values, index)


def _nearest(values: np.ndarray, to: float) -> int:
    """The index of the value nearest ``to``, the first of equals (scipy takes the first of an
    argsort, whose order among equals may depend on the CPU's sort kernel)."""
    return int(np.argmin(np.abs(values - to)))


def brentq(f: Callable[[float], float], xa: float, xb: float, xtol: float, rtol: float,
           maxiter: int = BRENTQ_MAXITER) -> float:
    """scipy.optimize.brentq(f, xa, xb, xtol=xtol, rtol=rtol): a root of ``f`` in [xa, xb]
    (f(xa), f(xb) of opposite signs), by scipy's Brent iteration step for step."""
    if xtol <= 0 or rtol < BRENTQ_RTOL_MIN:
        raise ValueError(f"brentq: xtol must be > 0 and rtol ≥ {BRENTQ_RTOL_MIN:g}")
    xpre, xcur = float(xa), float(xb)
    fpre, fcur = _finite(f, xpre), _finite(f, xcur)
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("brentq: f(a) and f(b) must have different signs")
    xblk = fblk = spre = scur = 0.0
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        spre, scur = _brent_step(xpre, xcur, xblk, fpre, fcur, fblk, spre, scur, sbis, delta)
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = _finite(f, xcur)
    raise RuntimeError(f"brentq: no convergence after {maxiter} iterations")


def _brent_step(xpre: float, xcur: float, xblk: float, fpre: float, fcur: float, fblk: float,
                spre: float, scur: float, sbis: float, delta: float) -> tuple[float, float]:
    """The next (spre, scur): an interpolation step when it is short enough, else bisection."""
    if abs(spre) > delta and abs(fcur) < abs(fpre):
        if xpre == xblk:
            stry = -fcur * (xcur - xpre) / (fcur - fpre)  # secant
        else:
            dpre = (fpre - fcur) / (xpre - xcur)
            dblk = (fblk - fcur) / (xblk - xcur)
            stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
        if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
            return scur, stry
    return sbis, sbis


def _finite(f: Callable[[float], float], x: float) -> float:
    fx = float(f(x))
    if math.isnan(fx):
        raise ValueError(f"brentq: f({x!r}) is nan")
    return fx
