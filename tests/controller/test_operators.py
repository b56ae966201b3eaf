"""P_n cascade (MATH.md §2): constants annihilated, P0[1], closed-form integrals, O(Ts²)."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from controller.operators import Chain, PnOperator

TS = 0.002


def run(n: int, x, duration: float, ts: float = TS) -> tuple[np.ndarray, np.ndarray]:
    """P_n of the signal x(t) sampled at ts from its own t = 0; returns (t, P_n[x](t))."""
    op = PnOperator(n, ts)
    t = np.arange(round(duration / ts) + 1) * ts
    return t, np.array([op.update(x(tk)) for tk in t])


def pn_monomial(n: int, m: int, t: np.ndarray) -> np.ndarray:
    """P_n[t^m] from the Laplace definition: m!·a(a−1)(a−2)·t^(m+6−n)/(m+6−n)!, a = n−m−1."""
    a = n - m - 1
    return math.factorial(m) * a * (a - 1) * (a - 2) * t ** (m + 6 - n) / math.factorial(m + 6 - n)


def ip_quad(p: int, f, t: float) -> float:
    """I_p[f](t) = ∫_0^t (t−σ)^(p−1)/(p−1)! f(σ) dσ by adaptive quadrature."""
    if p == 0:
        return f(t)
    return quad(lambda s: (t - s) ** (p - 1) / math.factorial(p - 1) * f(s), 0.0, t,
                epsabs=0.0, epsrel=1e-12, limit=200)[0]


def pn_quad(n: int, x, t: float) -> float:
    """P_n[x](t) from the time-domain formulas of MATH.md §2 (independent of the cascade table)."""
    def tq(q):
        return lambda s: s**q * x(s)

    if n == 0:
        return -ip_quad(3, tq(3), t)
    if n == 1:
        return -ip_quad(2, tq(3), t) + 3 * ip_quad(3, tq(2), t)
    if n == 2:
        return -ip_quad(1, tq(3), t) + 6 * ip_quad(2, tq(2), t) - 6 * ip_quad(3, tq(1), t)
    return -(t**3) * x(t) + 9 * ip_quad(1, tq(2), t) - 18 * ip_quad(2, tq(1), t) + 6 * ip_quad(
        3, tq(0), t
    )


def term_scale(n: int, t: float) -> float:
    """Σ|coefficient|·I_p[t^q] of P_n[1] at t: the size of the terms that must cancel."""
    terms = {0: [(1, 3, 3)], 1: [(1, 3, 2), (3, 2, 3)], 2: [(1, 3, 1), (6, 2, 2), (6, 1, 3)],
             3: [(1, 3, 0), (9, 2, 1), (18, 1, 2), (6, 0, 3)]}[n]
    return sum(c * t ** (q + p) * math.factorial(q) / math.factorial(q + p) for c, q, p in terms)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_pn_annihilates_a_constant(n: int) -> None:
    c = 2.5
    t, r = run(n, lambda _t: c, 2.0)
    # exact zero in continuous time; the trapezoidal cascade leaks at most c·t·Ts² (O(Ts²))
    assert np.all(np.abs(r) <= c * t * TS**2 + 1e-15)
    assert abs(r[-1]) <= 1e-5 * c * term_scale(n, t[-1])
    _t2, r2 = run(n, lambda _t: c, 2.0, TS / 2)
    assert abs(r2[-1]) < 0.3 * abs(r[-1])  # the leak is a discretisation error, not structural


def test_p0_of_one_is_minus_t6_over_120() -> None:
    t, r = run(0, lambda _t: 1.0, 2.0)
    exact = -(t**6) / 120
    assert r[-1] == pytest.approx(-(2.0**6) / 120, rel=1e-5)
    assert np.max(np.abs(r - exact)) <= 1e-5 * abs(exact[-1])


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_pn_of_polynomial_matches_laplace_closed_form(n: int) -> None:
    coeffs = [0.3, -1.2, 0.7, 0.25]  # x = Σ c_m t^m

    def x(s: float) -> float:
        return sum(c * s**m for m, c in enumerate(coeffs))

    errs = []
    for ts in (TS, TS / 2):
        t, r = run(n, x, 1.5, ts)
        exact = sum(c * pn_monomial(n, m, t) for m, c in enumerate(coeffs))
        errs.append(np.max(np.abs(r - exact)))
    scale = sum(abs(c) for c in coeffs) * term_scale(n, 1.5) * 1.5**3
    assert errs[0] <= 2e-6 * scale
    assert 3.0 < errs[0] / errs[1] < 5.0  # second order in Ts


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_pn_of_sine_matches_quadrature_to_second_order(n: int) -> None:
    def x(s: float) -> float:
        return 0.4 + math.sin(11.5 * s + 0.3)

    t_end = 1.2
    exact = pn_quad(n, x, t_end)
    errs = []
    for ts in (TS, TS / 2):
        _t, r = run(n, x, t_end, ts)
        errs.append(abs(r[-1] - exact))
    assert errs[0] <= 1e-5 * 1.4 * term_scale(n, t_end)  # 2 ms trapezoidal accuracy
    assert 3.0 < errs[0] / errs[1] < 5.0  # second order: halving Ts divides the error by ≈ 4


def test_chain_is_g0_plus_nested_trapezoidal_integrals_and_resets() -> None:
    c = Chain(TS)
    t = np.arange(501) * TS
    out = [c.update(1.0, 2.0, 3.0, 4.0) for _ in t]
    te = t[-1]
    exact = 1.0 + 2.0 * te + 3.0 * te**2 / 2 + 4.0 * te**3 / 6
    # trapezoid is exact up to linear integrands; the quadratic z2 leaves g3·t·Ts²/12 in z1
    assert out[-1] == pytest.approx(exact + 4.0 * te * TS**2 / 12, rel=1e-12)
    c.reset()
    assert c.update(7.0, 1.0, 1.0, 1.0) == 7.0


def test_operator_rejects_unknown_order() -> None:
    with pytest.raises(ValueError, match="n = 4"):
        PnOperator(4, TS)
