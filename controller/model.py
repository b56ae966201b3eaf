"""The predictor's model G* = G_θ*·M* (MATH.md §7): its parameters, their checks, and its exact
ZOH discretisation in the physical state x = [θm, θ̇m, θt, θ̇t] [rad, rad/s], stepped in plain
floats by :class:`ZohModel` (the Smith predictor's model and the set point's reference model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.filter_f import F_ORDERS
from protocol.scipy_c import expm


@dataclass(frozen=True, slots=True)
class ModelParams:
    """Predictor model and controller gains: w* [rad/s], τ*, μ* [s], k̂ [N·m/rad], Kd, α, F's
    time constant Tf [s] and denominator order (:data:`controller.filter_f.F_ORDERS`), and the
    reference model's gains (:mod:`controller.reference`; None: none)."""

    omega_rad_s: float
    tau_s: float
    mu_s: float
    k_nm_per_rad: float
    kd: float
    alpha: float
    filter_tf_s: float
    filter_order: int = 2
    reference: tuple[float, float] | None = None  # (α, Kd) of the set point's reference model


def model_matrix(omega_rad_s: float, mu_s: float) -> np.ndarray:
    """The continuous system matrix of G_θ*·M* with the held input u as a fifth state:
    x = [θm, θ̇m, θt, θ̇t, u]."""
    w2 = omega_rad_s * omega_rad_s
    m = np.zeros((5, 5))
    m[0, 1] = 1.0
    m[1, 0] = -1.0 / mu_s**2
    m[1, 1] = -2.0 / mu_s
    m[1, 4] = 1.0 / mu_s**2
    m[2, 3] = 1.0
    m[3, 0] = w2
    m[3, 2] = -w2
    return m


def model_zoh(omega_rad_s: float, mu_s: float, ts_s: float) -> tuple[float, ...]:
    """Exact ZOH discretisation of G_θ*·M* in x = [θm, θ̇m, θt, θ̇t], input u held over Ts.

    Returns the entries of [Ad | Bd] that are not structurally zero, row by row, as Python floats
    (numpy scalars would make every per-tick operation on the model state several times slower):
    (a00, a01, b0, a10, a11, b1, a20, a21, a22, a23, b2, a30, a31, a32, a33, b3).
    """
    e = expm(model_matrix(omega_rad_s, mu_s) * ts_s).tolist()
    return (
        e[0][0], e[0][1], e[0][4],
        e[1][0], e[1][1], e[1][4],
        e[2][0], e[2][1], e[2][2], e[2][3], e[2][4],
        e[3][0], e[3][1], e[3][2], e[3][3], e[3][4],
    )


def check_params(p: ModelParams, max_delay_s: float, ts_s: float, max_tf_s: float) -> None:
    """Raise ValueError naming the offending parameter of p (τ* up to max_delay_s within half a
    tick Ts, Tf up to max_tf_s [s])."""
    if not p.omega_rad_s > 0.0:
        raise ValueError(f"smith: omega_rad_s = {p.omega_rad_s}: must be > 0")
    if not 0.0 <= p.tau_s <= max_delay_s + 0.5 * ts_s:
        raise ValueError(f"smith: tau_s = {p.tau_s}: must be in [0, max_delay_s = {max_delay_s}]")
    if not p.mu_s > 0.0:
        raise ValueError(f"smith: mu_s = {p.mu_s}: must be > 0")
    if p.k_nm_per_rad == 0.0 or not math.isfinite(p.k_nm_per_rad):
        raise ValueError(f"smith: k_nm_per_rad = {p.k_nm_per_rad}: must be finite, non-zero")
    if not p.kd >= 0.0:
        raise ValueError(f"smith: kd = {p.kd}: must be >= 0")
    if not 0.0 < p.alpha < 2.0:
        raise ValueError(f"smith: alpha = {p.alpha}: must be in (0, 2)")
    if not 0.0 < p.filter_tf_s <= max_tf_s:
        raise ValueError(f"smith: filter_tf_s = {p.filter_tf_s}: must be in (0, {max_tf_s:g}]")
    if p.filter_order not in F_ORDERS:
        raise ValueError(f"smith: filter_order = {p.filter_order}: must be one of {F_ORDERS}")




class ZohModel:
    """The state x of G* and its step x[k+1] = Ad x[k] + Bd u[k] (:func:`model_zoh`'s ``_ad``)."""

    __slots__ = ("_ad", "_x0", "_x1", "_x2", "_x3")
    _ad: tuple[float, ...]
    _x0: float
    _x1: float
    _x2: float
    _x3: float

    def _advance(self, u: float) -> None:
        """x0[k+1] = Ad x0[k] + Bd u[k] (exact ZOH)."""
        (a00, a01, b0, a10, a11, b1, a20, a21, a22, a23, b2, a30, a31, a32, a33, b3) = self._ad
        x0, x1, x2, x3 = self._x0, self._x1, self._x2, self._x3
        self._x0 = a00 * x0 + a01 * x1 + b0 * u
        self._x1 = a10 * x0 + a11 * x1 + b1 * u
        self._x2 = a20 * x0 + a21 * x1 + a22 * x2 + a23 * x3 + b2 * u
        self._x3 = a30 * x0 + a31 * x1 + a32 * x2 + a33 * x3 + b3 * u

    @property
    def state(self) -> tuple[float, float, float, float]:
        """x = [θm, θ̇m, θt, θ̇t] now [rad, rad/s]."""
        return self._x0, self._x1, self._x2, self._x3
