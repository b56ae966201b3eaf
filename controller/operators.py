"""Algebraic operator P_n of MATH.md §2 in cascade (filter) form.

P_n[x] := L⁻¹{ s⁻³ d³/ds³ [sⁿ X(s)] }, with I_p the p-fold integral from the estimator's own start:

    P0[x] = −I3[t³x]
    P1[x] = −I2[t³x] + 3 I3[t²x]
    P2[x] = −I1[t³x] + 6 I2[t²x] − 6 I3[t x]
    P3[x] = −t³x     + 9 I1[t²x] − 18 I2[t x] + 6 I3[x]

A regressor is one :class:`Chain` r = g0 + z1, ż1 = g1 + z2, ż2 = g2 + z3, ż3 = g3, with zero
state at the (re)start and a trapezoidal discretisation, so r = g0 + I1[g1] + I2[g2] + I3[g3].
Time t is the local time in s since the (re)start; the unit of r is (unit of x)·s³ for every P_n.
The per-sample path uses plain Python floats only (O(1), about 1 µs per chain).
"""

from __future__ import annotations

# P_N_INPUTS[n][j] = (coefficient, power of t) of the input g_j of P_n[x]; None for a zero input.
P_N_INPUTS: tuple[tuple[tuple[float, int] | None, ...], ...] = (
    (None, None, None, (-1.0, 3)),
    (None, None, (-1.0, 3), (3.0, 2)),
    (None, (-1.0, 3), (6.0, 2), (-6.0, 1)),
    ((-1.0, 3), (9.0, 2), (-18.0, 1), (6.0, 0)),
)


class Chain:
    """One regressor chain r = g0 + I1[g1] + I2[g2] + I3[g3], trapezoidal, zero initial state."""

    __slots__ = ("_h", "_first", "_z1", "_z2", "_z3", "_d1", "_d2", "_d3")

    def __init__(self, ts: float) -> None:
        """ts: sample period [s]."""
        self._h = 0.5 * ts
        self.reset()

    def reset(self) -> None:
        """Zero the state; the next sample is t = 0 of the chain."""
        self._first = True
        self._z1 = self._z2 = self._z3 = 0.0
        self._d1 = self._d2 = self._d3 = 0.0

    def update(self, g0: float, g1: float, g2: float, g3: float) -> float:
        """Feed the four inputs at the current sample; return the regressor value r."""
        if self._first:
            self._first = False
            self._d3 = g3
            self._d2 = g2
            self._d1 = g1
            return g0
        h = self._h
        z3 = self._z3 + h * (g3 + self._d3)
        self._d3 = g3
        d2 = g2 + z3
        z2 = self._z2 + h * (d2 + self._d2)
        self._d2 = d2
        d1 = g1 + z2
        z1 = self._z1 + h * (d1 + self._d1)
        self._d1 = d1
        self._z3 = z3
        self._z2 = z2
        self._z1 = z1
        return g0 + z1


class PnOperator:
    """P_n[x](t) of one signal, sample by sample; t restarts at 0 on :meth:`reset`."""

    __slots__ = ("_chain", "_inputs", "_ts", "_k")

    def __init__(self, n: int, ts: float) -> None:
        """n: operator order 0..3; ts: sample period [s]."""
        if n not in range(4):
            raise ValueError(f"P_n is defined for n = 0..3, got n = {n}")
        self._inputs = P_N_INPUTS[n]
        self._ts = ts
        self._chain = Chain(ts)
        self._k = 0

    def reset(self) -> None:
        """Restart the operator: zero state, local time t = 0 at the next sample."""
        self._chain.reset()
        self._k = 0

    def update(self, x: float) -> float:
        """Feed x at local time t = k·ts; return P_n[x](t) [unit of x · s³]."""
        t = self._k * self._ts
        self._k += 1
        g = [0.0 if spec is None else spec[0] * t ** spec[1] * x for spec in self._inputs]
        return self._chain.update(g[0], g[1], g[2], g[3])
