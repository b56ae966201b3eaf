"""The filtered Smith predictor's robustness filter F (MATH.md §7, docs/prelock.md): its design and
discretisation.

F = (b2 s² + b1 s + 1)/((Tf s + 1)^n (s/p + 1)) with F(0) = 1 and F(±jw*) = e^(±jw*τ*):
c = e^(jwτ)(1 + jTf w)^n (1 + jw/p), b2 = (1 − Re c)/w², b1 = Im c/w. n = 2 is MATH.md §7's
biproper F; n = 3 (the pre-lock tuning's) is strictly proper. p is the gauge noise's roll-off pole
(:class:`controller.noise.NoiseBudget`; 0 = none). It is discretised by Tustin prewarped at w*,
so F_d(e^(jw*Ts)) = e^(jw*τ*) and the discrete loop cancels the model poles e^(±jw*Ts) exactly.
The discrete filter is a direct form II transposed of order ≤ MAX_ORDER, its coefficients as
the flat tuple (b0 … b4, a1 … a4) the predictor steps in plain floats.
"""

from __future__ import annotations

import math

import numpy as np

from controller import dsp

F_ORDERS = (2, 3)  # denominator order n of F: (Tf s + 1)^n
MAX_ORDER = 4  # n = 3 with the roll-off pole
PASS_THROUGH = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # F = 1 (the plain predictor)


def filter_f_continuous(omega_rad_s: float, tau_s: float, tf_s: float, order: int = 2,
                        rolloff_rad_s: float = 0.0) -> tuple[float, float]:
    """(b2, b1) of F with F(jw) = e^(jwτ): Tf [s], n = ``order``, p = ``rolloff_rad_s``
    [rad/s] (0 = no roll-off pole)."""
    c = complex(math.cos(omega_rad_s * tau_s), math.sin(omega_rad_s * tau_s))
    c *= complex(1.0, tf_s * omega_rad_s) ** order
    if rolloff_rad_s > 0.0:
        c *= complex(1.0, omega_rad_s / rolloff_rad_s)
    return (1.0 - c.real) / omega_rad_s**2, c.imag / omega_rad_s


def filter_f_response(s: np.ndarray, omega_rad_s: float, tau_s: float, tf_s: float,
                      order: int = 2, rolloff_rad_s: float = 0.0) -> np.ndarray:
    """F(s) at the complex frequencies ``s`` [rad/s]."""
    b2, b1 = filter_f_continuous(omega_rad_s, tau_s, tf_s, order, rolloff_rad_s)
    f = (b2 * s * s + b1 * s + 1.0) / (tf_s * s + 1.0) ** order
    return f / (s / rolloff_rad_s + 1.0) if rolloff_rad_s > 0.0 else f


def filter_f_discrete(omega_rad_s: float, tau_s: float, tf_s: float, ts_s: float,
                      order: int = 2, rolloff_rad_s: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) in z⁻¹ of F by Tustin prewarped at w, so F_d(e^(jwTs)) = e^(jwτ), F_d(1) = 1;
    of order n (+1 with the roll-off pole p > 0 [rad/s])."""
    if order not in F_ORDERS:
        raise ValueError(f"smith: filter_order = {order}: must be one of {F_ORDERS}")
    b2, b1 = filter_f_continuous(omega_rad_s, tau_s, tf_s, order, rolloff_rad_s)
    kk = omega_rad_s / math.tan(0.5 * omega_rad_s * ts_s)
    dm = np.array([1.0, -1.0])  # 1 − z⁻¹
    dp = np.array([1.0, 1.0])  # 1 + z⁻¹
    num = (b2 * kk * kk * np.convolve(dm, dm) + b1 * kk * np.convolve(dm, dp)
           + np.convolve(dp, dp))
    den1 = tf_s * kk * dm + dp
    den = np.convolve(den1, den1)
    for _ in range(order - 2):
        num, den = np.convolve(num, dp), np.convolve(den, den1)
    if rolloff_rad_s > 0.0:
        num = np.convolve(num, dp)
        den = np.convolve(den, kk / rolloff_rad_s * dm + dp)
    return num / den[0], den / den[0]


def direct_form(b: np.ndarray, a: np.ndarray) -> tuple[float, ...]:
    """(b0 … b4, a1 … a4) of (b, a), padded with zeros to :data:`MAX_ORDER`."""
    b = np.pad(b, (0, MAX_ORDER + 1 - len(b)))
    a = np.pad(a, (0, MAX_ORDER + 1 - len(a)))
    return tuple(float(x) for x in (*b, *a[1:]))


def rest_state(fb: tuple[float, ...], e: float) -> tuple[float, ...]:
    """The direct form's states (s1 … s4) at rest for a constant input e (output e: F(1) = 1)."""
    b, a = fb[:MAX_ORDER + 1], (1.0, *fb[MAX_ORDER + 1:])
    states, acc = [], 0.0
    for j in range(MAX_ORDER, 0, -1):
        acc += (b[j] - a[j]) * e
        states.append(acc)
    return tuple(reversed(states))


def refiltered_state(fb: tuple[float, ...], e: np.ndarray
                     ) -> tuple[tuple[float, ...], np.ndarray]:
    """The direct form's states (s1 … s4) after the input history e, from rest at e[0], and
    its output over e."""
    b, a = np.array(fb[:MAX_ORDER + 1]), np.array((1.0, *fb[MAX_ORDER + 1:]))
    f, zf = dsp.lfilter(b, a, e, zi=np.array(rest_state(fb, float(e[0]))))
    return tuple(float(z) for z in zf), f
