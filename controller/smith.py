"""Smith predictor with fractional feedback R = Kd·D^α (MATH.md §7: reconstructed Fig. 7, eq. 30).

    u = θm* = r − Kd·D^α[ŷ],   y_meas = θm,enc − Γ̂/k̂,   e = y_meas − G*e^(−τ*s)u
    plain:     ŷ = G*u + e
    filtered:  ŷ = G*u + F(s)e   (Normey-Rico & Camacho)

G* = G_θ*·M*, G_θ* = w*²/(s² + w*²), M* = 1/(1 + μ*s)², discretised exactly (ZOH of u, matrix
exponential) in the physical state x = [θm, θ̇m, θt, θ̇t], so the state stays meaningful across a
retune. The delayed output is read from the stored history of the undelayed model, y_d[k] = y0[k−d],
d = round(τ*/Ts) (§7 notes i, iv). F = (b2 s² + b1 s + 1)/(Tf s + 1)^n, n = 2 (§7) or 3 (strictly
proper, the pre-lock tuning's, MATH.md §6.1), with F(0) = 1 and F(±jw*) = e^(±jw*·d·Ts)
(c = e^(jwτ)(1 + jTf w)^n, b2 = (1 − Re c)/w², b1 = Im c/w), discretised by Tustin prewarped at w*,
so the discrete loop cancels the model poles e^(±jw*Ts) exactly.

Retunes are applied at the start of the next sample and are bumpless (§7 note ii): F (w*, τ*, Tf)
is re-run over the stored e history recomputed with the new d and k̂, and the jump in the D^α input
Kd·ŷ is added to D^α's memory. A new α needs a new D^α, started at rest at that sample's input:
the old filter's output at that sample is carried as an offset in θm* that decays with
``transfer_s`` (bumpless transfer, MATH.md §6.1). The first sample starts everything at rest at the
measured θm (§7 note iii). Units: angles [rad], Γ̂ [N·m], k̂ [N·m/rad], w* [rad/s], τ*, μ*, Tf,
Ts [s]. ``step`` is O(1) in plain floats; ``retune`` costs O(history) when applied.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import linalg, signal

from controller.fractional import FractionalDerivative, FractionalSettings, resolve_ts
from controller.tuning import Tunings

PREDICTORS = ("filtered", "plain")
F_ORDERS = (2, 3)  # denominator order n of F: (Tf s + 1)^n
F_HISTORY_TC = 20.0  # F is re-run over this many Tf of history on a retune


@dataclass(frozen=True, slots=True)
class ModelParams:
    """Predictor model and controller gains: w* [rad/s], τ*, μ* [s], k̂ [N·m/rad], Kd, α, and
    F's time constant Tf [s] and denominator order (:data:`F_ORDERS`)."""

    omega_rad_s: float
    tau_s: float
    mu_s: float
    k_nm_per_rad: float
    kd: float
    alpha: float
    filter_tf_s: float
    filter_order: int = 2


def model_zoh(omega_rad_s: float, mu_s: float, ts_s: float) -> tuple[float, ...]:
    """Exact ZOH discretisation of G_θ*·M* in x = [θm, θ̇m, θt, θ̇t], input u held over Ts.

    Returns the entries of [Ad | Bd] that are not structurally zero, row by row:
    (a00, a01, b0, a10, a11, b1, a20, a21, a22, a23, b2, a30, a31, a32, a33, b3).
    """
    w2 = omega_rad_s * omega_rad_s
    m = np.zeros((5, 5))
    m[0, 1] = 1.0
    m[1, 0] = -1.0 / mu_s**2
    m[1, 1] = -2.0 / mu_s
    m[1, 4] = 1.0 / mu_s**2
    m[2, 3] = 1.0
    m[3, 0] = w2
    m[3, 2] = -w2
    e = linalg.expm(m * ts_s)
    return (
        e[0, 0], e[0, 1], e[0, 4],
        e[1, 0], e[1, 1], e[1, 4],
        e[2, 0], e[2, 1], e[2, 2], e[2, 3], e[2, 4],
        e[3, 0], e[3, 1], e[3, 2], e[3, 3], e[3, 4],
    )


def filter_f_continuous(omega_rad_s: float, tau_s: float, tf_s: float,
                        order: int = 2) -> tuple[float, float]:
    """(b2, b1) of F = (b2 s² + b1 s + 1)/(Tf s + 1)^n, n = ``order``, with F(jw) = e^(jwτ)."""
    c = complex(math.cos(omega_rad_s * tau_s), math.sin(omega_rad_s * tau_s))
    c *= complex(1.0, tf_s * omega_rad_s) ** order
    return (1.0 - c.real) / omega_rad_s**2, c.imag / omega_rad_s


def filter_f_sections(omega_rad_s: float, tau_s: float, tf_s: float, ts_s: float,
                      order: int = 2) -> tuple[float, ...]:
    """F by Tustin prewarped at w (F_d(e^(jwTs)) = e^(jwτ), F_d(1) = 1) as the biquad
    (b0, b1, b2, a1, a2) of (b2 s² + b1 s + 1)/(Tf s + 1)² in z⁻¹, then the lag (g0, g1, a) of
    1/(Tf s + 1) for order 3 (strictly proper: gauge noise rolled off) or (1, 0, 0) for 2."""
    if order not in F_ORDERS:
        raise ValueError(f"smith: filter_order = {order}: must be one of {F_ORDERS}")
    b2, b1 = filter_f_continuous(omega_rad_s, tau_s, tf_s, order)
    kk = omega_rad_s / math.tan(0.5 * omega_rad_s * ts_s)
    dm = np.array([1.0, -1.0])  # 1 − z⁻¹
    dp = np.array([1.0, 1.0])  # 1 + z⁻¹
    num = (b2 * kk * kk * np.convolve(dm, dm) + b1 * kk * np.convolve(dm, dp)
           + np.convolve(dp, dp))
    den1 = tf_s * kk * dm + dp
    num, den = num / den1[0] ** 2, np.convolve(den1, den1) / den1[0] ** 2
    lag = (dp / den1[0], den1 / den1[0]) if order == 3 else (np.array([1.0, 0.0]), np.zeros(2))
    return (*(float(v) for v in num), float(den[1]), float(den[2]),
            float(lag[0][0]), float(lag[0][1]), float(lag[1][1]))


def filter_f_discrete(
    omega_rad_s: float, tau_s: float, tf_s: float, ts_s: float, order: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) in z⁻¹ of F (:func:`filter_f_sections` as one filter)."""
    b0, b1, b2, a1, a2, g0, g1, al = filter_f_sections(omega_rad_s, tau_s, tf_s, ts_s, order)
    if order == 2:
        return np.array([b0, b1, b2]), np.array([1.0, a1, a2])
    return (np.convolve([b0, b1, b2], [g0, g1]), np.convolve([1.0, a1, a2], [1.0, al]))


def _refilter(fb: tuple[float, ...], e: np.ndarray) -> tuple[float, float, float]:
    """States (biquad s1, s2; lag s3) of F after the input e, from rest at e[0]."""
    b0, b1, b2, a1, a2, g0, g1, al = fb
    b, a = np.array([b0, b1, b2]), np.array([1.0, a1, a2])
    f, zf = signal.lfilter(b, a, e, zi=signal.lfilter_zi(b, a) * e[0])
    rest = [(g1 - al) * f[0]]  # the lag at rest for f[0] (output f[0]: unit DC gain)
    _, z3 = signal.lfilter([g0, g1], [1.0, al], f, zi=rest)
    return float(zf[0]), float(zf[1]), float(z3[0])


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


def _output_now(d: FractionalDerivative, x: float) -> float:
    """The output D^α would give for the input x at this sample (its state untouched)."""
    return copy.deepcopy(d).update(x)


class SmithPredictor:
    """Smith predictor + Kd·D^α; ``step(r, theta_m, gauge) -> theta_m_ref`` per tick [rad]."""

    __slots__ = (
        "ts_s", "predictor", "fractional", "max_delay_s", "params", "_transfer_gain",
        "_ad", "_d", "_inv_k", "_kd", "_fb", "_fs1", "_fs2", "_fs3", "_dalpha", "_transfer",
        "_x0", "_x1", "_x2", "_x3", "_y0h", "_th", "_gh", "_i", "_n", "_ne", "_pending",
        "_started", "y_meas", "y_hat", "prediction_error", "u",
    )

    def __init__(
        self,
        ts_s: float,
        predictor: str,
        filter_tf_s: float,
        omega_rad_s: float,
        tau_s: float,
        mu_s: float,
        k_nm_per_rad: float,
        kd: float,
        alpha: float,
        fractional: FractionalSettings,
        max_delay_s: float,
        max_filter_tf_s: float | None = None,
        transfer_s: float = 0.0,
        filter_order: int = 2,
    ) -> None:
        """Ts [s]; predictor "filtered" | "plain"; Tf [s]; initial model and gains (see
        :class:`ModelParams`); D^α band limits; max_delay_s [s] sizes the history (τ* ≤ it), as
        max_filter_tf_s [s] (default Tf) does for a retune's Tf; transfer_s [s]: time constant of
        the bumpless transfer at a change of α (0: none, the jump is left in θm*); filter_order:
        F's denominator order (:data:`F_ORDERS`)."""
        if predictor not in PREDICTORS:
            raise ValueError(f"smith: predictor = {predictor!r}: must be one of {PREDICTORS}")
        if not ts_s > 0.0:
            raise ValueError(f"smith: ts_s = {ts_s}: must be > 0")
        if not filter_tf_s > 0.0:
            raise ValueError(f"smith: filter_tf_s = {filter_tf_s}: must be > 0")
        if not max_delay_s >= 0.0:
            raise ValueError(f"smith: max_delay_s = {max_delay_s}: must be >= 0")
        if not transfer_s >= 0.0:
            raise ValueError(f"smith: transfer_s = {transfer_s}: must be >= 0")
        self.ts_s = float(ts_s)
        self.predictor = predictor
        self.fractional = fractional
        self.max_delay_s = float(max_delay_s)
        max_tf = float(filter_tf_s if max_filter_tf_s is None else max_filter_tf_s)
        self._ne = int(math.ceil(F_HISTORY_TC * max_tf / ts_s))
        self._n = int(round(max_delay_s / ts_s)) + self._ne + 2
        self._transfer = 0.0
        self._transfer_gain = math.exp(-ts_s / transfer_s) if transfer_s > 0.0 else 0.0
        p = ModelParams(omega_rad_s, tau_s, mu_s, k_nm_per_rad, kd, alpha, float(filter_tf_s),
                        int(filter_order))
        self._check(p, max_tf)
        self.params = p
        self._dalpha = FractionalDerivative.from_settings(alpha, ts_s, fractional)
        self._set_model(p)
        self._fs1 = self._fs2 = self._fs3 = 0.0
        self._pending: ModelParams | None = None
        self._started = False
        self.y_meas = self.y_hat = self.prediction_error = self.u = math.nan

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float | None = None) -> SmithPredictor:
        """Build from hil.toml [smith], [tuning], [fractional]; Ts [s] defaults to the rig tick.
        It starts with the pre-lock tuning ([tuning.prelock]) if enabled, else the performance
        one. The history size is smith.max_delay_s if present, else estimator.tau_max_s.
        """
        s = cfg["smith"]
        omega = float(s["omega0_rad_s"])
        tunings = Tunings.from_config(cfg)
        gains = tunings.gains(omega, identified=False)
        max_delay = s.get("max_delay_s", cfg["estimator"]["tau_max_s"])
        return cls(
            ts_s=resolve_ts(ts_s),
            predictor=str(s["predictor"]),
            filter_tf_s=gains.filter_tf_s,
            omega_rad_s=omega,
            tau_s=float(s["tau0_s"]),
            mu_s=float(s["mu0_s"]),
            k_nm_per_rad=float(s["k0_nm_per_rad"]),
            kd=gains.kd,
            alpha=gains.alpha,
            fractional=FractionalSettings.from_config(cfg),
            max_delay_s=float(max_delay),
            max_filter_tf_s=tunings.max_tf_s,
            transfer_s=float(s["transfer_s"]),
            filter_order=gains.filter_order,
        )

    # ---------------------------------------------------------------- configuration

    @property
    def delay_samples(self) -> int:
        """The integer model delay d = round(τ*/Ts) in use."""
        return self._d

    @property
    def filter_tf_s(self) -> float:
        """Tf [s] of F in use."""
        return self.params.filter_tf_s

    def _check(self, p: ModelParams, max_tf_s: float | None = None) -> None:
        """Raise ValueError naming the offending parameter (Tf up to max_tf_s [s], default the
        history's)."""
        most = self._ne * self.ts_s / F_HISTORY_TC if max_tf_s is None else max_tf_s
        check_params(p, self.max_delay_s, self.ts_s, most * (1.0 + 1e-9))

    def _set_model(self, p: ModelParams) -> None:
        """Install model, delay, gauge gain, Kd and F for p (states untouched)."""
        self._ad = model_zoh(p.omega_rad_s, p.mu_s, self.ts_s)
        self._d = int(round(p.tau_s / self.ts_s))
        self._inv_k = 1.0 / p.k_nm_per_rad
        self._kd = p.kd
        if self.predictor == "filtered":
            self._fb = filter_f_sections(p.omega_rad_s, self._d * self.ts_s, p.filter_tf_s,
                                         self.ts_s, p.filter_order)
        else:
            self._fb = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)

    def retune(
        self,
        omega: float,
        tau: float,
        mu: float,
        kd: float,
        alpha: float,
        k: float | None = None,
        tf: float | None = None,
        order: int | None = None,
    ) -> None:
        """Request new w* [rad/s], τ* [s], μ* [s], Kd, α (and k̂ [N·m/rad], F's Tf [s] and
        order); applied bumplessly at the start of the next :meth:`step`. A change of α rebuilds
        D^α at rest, its memory lost: the output difference goes through the bumpless transfer."""
        old = self.params
        p = ModelParams(float(omega), float(tau), float(mu),
                        float(old.k_nm_per_rad if k is None else k), float(kd), float(alpha),
                        old.filter_tf_s if tf is None else float(tf),
                        old.filter_order if order is None else int(order))
        self._check(p)
        self._pending = p

    # ---------------------------------------------------------------- per sample

    def reset(self, theta_m_rad: float, gauge_nm: float) -> None:
        """Start at rest: model and history at θm, F and D^α at rest for the current inputs."""
        n = self._n
        self._x0 = self._x2 = float(theta_m_rad)
        self._x1 = self._x3 = 0.0
        self._y0h = [float(theta_m_rad)] * n
        self._th = [float(theta_m_rad)] * n
        self._gh = [float(gauge_nm)] * n
        self._i = 0
        e = theta_m_rad - gauge_nm * self._inv_k - theta_m_rad
        self._f_rest(e)
        self._dalpha.reset_to(self._kd * (theta_m_rad + e))
        self._started = True

    def _f_rest(self, e: float) -> None:
        """F state at rest for a constant input e (output e, since F(1) = 1)."""
        b0, b1, b2, a1, a2, g0, g1, al = self._fb
        self._fs2 = b2 * e - a2 * e
        self._fs1 = b1 * e - a1 * e + self._fs2
        self._fs3 = g1 * e - al * e

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """One tick: set point r [rad], encoder θm [rad], gauge Γ̂ [N·m] -> θm* [rad]."""
        if not self._started:
            self.reset(theta_m_rad, gauge_nm)
        if self._pending is not None:
            self._apply_retune(theta_m_rad, gauge_nm)
        n = self._n
        i = self._i
        y_meas = theta_m_rad - gauge_nm * self._inv_k
        y0 = self._x2
        self._y0h[i] = y0
        self._th[i] = theta_m_rad
        self._gh[i] = gauge_nm
        e = y_meas - self._y0h[i - self._d]  # negative index wraps: ring buffer
        b0, b1, b2, a1, a2, g0, g1, al = self._fb
        f = b0 * e + self._fs1
        self._fs1 = b1 * e - a1 * f + self._fs2
        self._fs2 = b2 * e - a2 * f
        fl = g0 * f + self._fs3
        self._fs3 = g1 * f - al * fl
        y_hat = y0 + fl
        u = r_rad - self._dalpha.update(self._kd * y_hat) - self._transfer
        self._transfer *= self._transfer_gain
        self._advance(u)
        self._i = i + 1 if i + 1 < n else 0
        self.y_meas = y_meas
        self.prediction_error = e
        self.y_hat = y_hat
        self.u = u
        return u

    def coast(self) -> float:
        """A tick whose sensors never came (link cut, lost frames): the undelayed model goes on
        with the held output, so its history stays aligned with the plant's ticks; F and D^α
        keep their memory. Returns the held θm* [rad]."""
        n, i = self._n, self._i
        self._y0h[i] = self._x2
        self._th[i] = self._th[i - 1]
        self._gh[i] = self._gh[i - 1]
        self._advance(self.u)
        self._i = i + 1 if i + 1 < n else 0
        return self.u

    def _advance(self, u: float) -> None:
        """x0[k+1] = Ad x0[k] + Bd u[k] (exact ZOH)."""
        (a00, a01, b0, a10, a11, b1, a20, a21, a22, a23, b2, a30, a31, a32, a33, b3) = self._ad
        x0, x1, x2, x3 = self._x0, self._x1, self._x2, self._x3
        self._x0 = a00 * x0 + a01 * x1 + b0 * u
        self._x1 = a10 * x0 + a11 * x1 + b1 * u
        self._x2 = a20 * x0 + a21 * x1 + a22 * x2 + a23 * x3 + b2 * u
        self._x3 = a30 * x0 + a31 * x1 + a32 * x2 + a33 * x3 + b3 * u

    # ---------------------------------------------------------------- retune

    def _y_hat_now(self, theta_m_rad: float, gauge_nm: float) -> float:
        """ŷ this sample would have with the installed parameters (no state change)."""
        e = theta_m_rad - gauge_nm * self._inv_k - self._y0h[self._i - self._d]
        return self._x2 + self._fb[5] * (self._fb[0] * e + self._fs1) + self._fs3

    def _apply_retune(self, theta_m_rad: float, gauge_nm: float) -> None:
        """Install the pending parameters at the start of this sample without a kick in u."""
        p_new, self._pending = self._pending, None
        # the current y0 belongs to this sample's history slot for both ŷ evaluations
        self._y0h[self._i] = self._x2
        x_old = self._kd * self._y_hat_now(theta_m_rad, gauge_nm)
        new_alpha = p_new.alpha != self.params.alpha
        self.params = p_new
        self._set_model(p_new)
        self._refilter_f()
        x_new = self._kd * self._y_hat_now(theta_m_rad, gauge_nm)
        if not new_alpha:
            self._dalpha.shift_memory(x_new - x_old)
            return
        # a new D^α at rest at this sample's input; the old one's output now is carried over
        old = self._dalpha
        self._dalpha = FractionalDerivative.from_settings(p_new.alpha, self.ts_s, self.fractional)
        self._dalpha.reset_to(x_new)
        if self._transfer_gain > 0.0:
            self._transfer += _output_now(old, x_old)

    def _refilter_f(self) -> None:
        """Re-run the new F over the last n_e samples of e, recomputed with the new d and k̂."""
        if self.predictor != "filtered":
            return
        n, i, ne, d = self._n, self._i, self._ne, self._d
        idx = np.arange(i - ne, i) % n
        th = np.asarray(self._th)[idx]
        gh = np.asarray(self._gh)[idx]
        y0 = np.asarray(self._y0h)[(idx - d) % n]
        self._fs1, self._fs2, self._fs3 = _refilter(self._fb, th - gh * self._inv_k - y0)
