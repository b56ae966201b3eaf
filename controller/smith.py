"""Smith predictor with fractional feedback R = Kd·D^α (MATH.md §7: reconstructed Fig. 7, eq. 30).

    u = θm* = r − Kd·D^α[ŷ],   y_meas = θm,enc − Γ̂/k̂,   e = y_meas − G*e^(−τ*s)u
    plain:     ŷ = G*u + e
    filtered:  ŷ = G*u + F(s)e   (Normey-Rico & Camacho)

G* = G_θ*·M*, G_θ* = w*²/(s² + w*²), M* = 1/(1 + μ*s)², discretised exactly (ZOH of u, matrix
exponential) in the physical state x = [θm, θ̇m, θt, θ̇t], so the state stays meaningful across a
retune. The delayed output is read from the stored history of the undelayed model, y_d[k] = y0[k−d],
d = round(τ*/Ts) (§7 notes i, iv). F (:mod:`controller.filter_f`) has F(0) = 1 and
F(±jw*) = e^(±jw*·d·Ts); its Tf and order n come with each tuning (n = 3 for the pre-lock one,
docs/prelock.md), and each (re)design gives it the roll-off pole that keeps the gauge noise in θm*
within budget (:class:`controller.noise.NoiseBudget`, from the noise estimated so far), if needed.

While the pre-lock tuning is in force its set point goes through a reference model
(:mod:`controller.reference`): u = u_m − Kd·D^α[ŷ − y_m], else u = r − Kd·D^α[ŷ].

Retunes are applied at the start of the next sample and are bumpless (§7 note ii): F is re-run
over the stored e history recomputed with the new d and k̂, and the jump of D^α's input is added to
its memory. A new α or reference model needs a new D^α: it is run over the history of its input
(ŷ, y_m as if it had been in use), and what is left of the jump in θm* decays with ``transfer_s``
(docs/prelock.md). The first sample starts everything at rest at the measured θm (§7 note iii).
Units: angles [rad], Γ̂ [N·m], k̂ [N·m/rad], w* [rad/s], τ*, μ*, Tf, Ts [s]. ``step`` is O(1) in
plain floats; ``retune`` costs O(history) when applied.
"""

from __future__ import annotations

import math
from typing import Any

from controller.bumpless import BumplessRetune
from controller.filter_f import (
    PASS_THROUGH,
    direct_form,
    filter_f_discrete,
    rest_state,
)
from controller.fractional import FractionalDerivative, FractionalSettings, resolve_ts
from controller.model import ModelParams, check_params, model_zoh
from controller.noise import GaugeNoise, NoiseBudget
from controller.reference import reference_model
from controller.tuning import Tunings

PREDICTORS = ("filtered", "plain")
F_HISTORY_TC = 20.0  # F is re-run over this many Tf of history on a retune


class SmithPredictor(BumplessRetune):
    """Smith predictor + Kd·D^α; ``step(r, theta_m, gauge) -> theta_m_ref`` per tick [rad]."""

    __slots__ = (
        "max_delay_s", "filter_rolloff_rad_s", "noise_budget", "gauge_noise",
        "_started", "y_meas", "y_hat", "prediction_error", "u",
    )

    def __init__(self, ts_s: float, predictor: str, initial: ModelParams,
                 fractional: FractionalSettings, max_delay_s: float, *,
                 max_filter_tf_s: float | None = None, transfer_s: float = 0.0,
                 noise_budget: NoiseBudget | None = None) -> None:
        """Ts [s]; predictor "filtered" | "plain"; the initial model, gains and F; D^α band
        limits; max_delay_s [s] sizes the history (τ* ≤ it), as max_filter_tf_s [s] (default the
        initial Tf) does for a retune's Tf; transfer_s [s]: time constant of the bumpless
        transfer at a change of α (0: none, the jump is left in θm*); noise_budget: F's roll-off
        for the gauge noise (None: no roll-off pole)."""
        if predictor not in PREDICTORS:
            raise ValueError(f"smith: predictor = {predictor!r}: must be one of {PREDICTORS}")
        if not ts_s > 0.0:
            raise ValueError(f"smith: ts_s = {ts_s}: must be > 0")
        for name, value in (("max_delay_s", max_delay_s), ("transfer_s", transfer_s)):
            if not value >= 0.0:
                raise ValueError(f"smith: {name} = {value}: must be >= 0")
        self.ts_s = float(ts_s)
        self.predictor = predictor
        self.fractional = fractional
        self.max_delay_s = float(max_delay_s)
        self.filter_rolloff_rad_s = 0.0  # F's roll-off pole in use [rad/s] (0: none)
        self.noise_budget = noise_budget
        self.gauge_noise = None if noise_budget is None else GaugeNoise(ts_s,
                                                                        noise_budget.average_s)
        max_tf = float(initial.filter_tf_s if max_filter_tf_s is None else max_filter_tf_s)
        self._ne = int(math.ceil(F_HISTORY_TC * max_tf / ts_s))
        self._n = int(round(max_delay_s / ts_s)) + self._ne + 2
        self._transfer = 0.0
        self._transfer_gain = math.exp(-ts_s / transfer_s) if transfer_s > 0.0 else 0.0
        self._check(initial, max_tf)
        self.params = initial
        self._dalpha = FractionalDerivative.from_settings(initial.alpha, ts_s, fractional)
        self._set_model(initial)
        self._ref = None  # built at the first sample, if params ask
        self._fs1 = self._fs2 = self._fs3 = self._fs4 = 0.0
        self._pending = None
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
        initial = ModelParams(omega, float(s["tau0_s"]), float(s["mu0_s"]),
                              float(s["k0_nm_per_rad"]), gains.kd, gains.alpha,
                              gains.filter_tf_s, gains.filter_order, gains.reference)
        return cls(resolve_ts(ts_s), str(s["predictor"]), initial,
                   FractionalSettings.from_config(cfg), float(max_delay),
                   max_filter_tf_s=tunings.max_tf_s, transfer_s=float(s["transfer_s"]),
                   noise_budget=NoiseBudget.from_config(cfg))

    # ---------------------------------------------------------------- configuration

    @property
    def delay_samples(self) -> int:
        """The integer model delay d = round(τ*/Ts) in use."""
        return self._d

    @property
    def requested(self) -> ModelParams:
        """The parameters the next step will use: a pending retune's, else those in use (two
        locks in one tick each build on the other)."""
        return self.params if self._pending is None else self._pending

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
        """Install model, delay, gauge gain, Kd and F for p with the D^α in use (states
        untouched)."""
        self._ad = model_zoh(p.omega_rad_s, p.mu_s, self.ts_s)
        self._d = int(round(p.tau_s / self.ts_s))
        self._inv_k = 1.0 / p.k_nm_per_rad
        self._kd = p.kd
        if self.predictor == "filtered":
            tau = self._d * self.ts_s
            self.filter_rolloff_rad_s = (0.0 if self.noise_budget is None else
                                         self.noise_budget.rolloff_for(self.gauge_noise,
                                                                       self._dalpha, p, tau))
            self._fb = direct_form(*filter_f_discrete(p.omega_rad_s, tau, p.filter_tf_s,
                                                      self.ts_s, p.filter_order,
                                                      self.filter_rolloff_rad_s))
        else:
            self._fb = PASS_THROUGH

    def retune(self, omega: float, tau: float, mu: float, kd: float, alpha: float,
               k: float | None = None, tf: float | None = None, order: int | None = None,
               reference: tuple[float, float] | None = None) -> None:
        """Request new w* [rad/s], τ* [s], μ* [s], Kd, α (and k̂ [N·m/rad], F's Tf [s] and
        order, the reference model's (α, Kd) or None for none); applied bumplessly at the start
        of the next :meth:`step` (:meth:`_apply_retune`)."""
        old = self.params
        ref = None if reference is None else (float(reference[0]), float(reference[1]))
        p = ModelParams(float(omega), float(tau), float(mu),
                        float(old.k_nm_per_rad if k is None else k), float(kd), float(alpha),
                        old.filter_tf_s if tf is None else float(tf),
                        old.filter_order if order is None else int(order), ref)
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
        self._ymh = [float(theta_m_rad)] * n
        self._i = 0
        e = theta_m_rad - gauge_nm * self._inv_k - theta_m_rad
        self._fs1, self._fs2, self._fs3, self._fs4 = rest_state(self._fb, e)  # F(1) = 1
        self._ref = reference_model(self.params, self._ad, self.state, self.ts_s, self.fractional)
        y_m = 0.0 if self._ref is None else theta_m_rad
        x = self._kd * (theta_m_rad + e - y_m)
        self._xh = [x] * n
        self._dalpha.reset_to(x)
        self._started = True

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """One tick: set point r [rad], encoder θm [rad], gauge Γ̂ [N·m] -> θm* [rad]."""
        if not self._started:
            self.reset(theta_m_rad, gauge_nm)
        pending = self._pending
        if pending is not None:
            self._apply_retune(pending, theta_m_rad, gauge_nm)
        if self.gauge_noise is not None:
            self.gauge_noise.update(gauge_nm)
        n = self._n
        i = self._i
        y_meas = theta_m_rad - gauge_nm * self._inv_k
        y0 = self._x2
        self._y0h[i] = y0
        self._th[i] = theta_m_rad
        self._gh[i] = gauge_nm
        e = y_meas - self._y0h[i - self._d]  # negative index wraps: ring buffer
        b0, b1, b2, b3, b4, a1, a2, a3, a4 = self._fb
        f = b0 * e + self._fs1
        self._fs1 = b1 * e - a1 * f + self._fs2
        self._fs2 = b2 * e - a2 * f + self._fs3
        self._fs3 = b3 * e - a3 * f + self._fs4
        self._fs4 = b4 * e - a4 * f
        y_hat = y0 + f
        ref = self._ref
        if ref is None:
            x = self._xh[i] = self._kd * y_hat
            u = r_rad - self._dalpha.update(x)
        else:
            y_m = self._ymh[i] = ref._x2  # this sample's, before the model steps
            x = self._xh[i] = self._kd * (y_hat - y_m)
            u = ref.step(r_rad) - self._dalpha.update(x)
        if self._transfer:
            u -= self._transfer
            self._transfer *= self._transfer_gain
        self._advance(u)
        self._i = i + 1 if i + 1 < n else 0
        self.y_meas = y_meas
        self.prediction_error = e
        self.y_hat = y_hat
        self.u = u
        return u

    def hold_at(self, theta_m_rad: float, gauge_nm: float) -> float:
        """A tick with the drive applying no set points, holding the arm (controller.takeover):
        θm* is θm, so that enabling the drive moves nothing, and the next step starts at rest at
        the θm it measures (:meth:`reset`); no prediction error meanwhile. Returns θm [rad]."""
        self._started = False
        self._transfer = 0.0
        self.y_meas = self.y_hat = theta_m_rad - gauge_nm * self._inv_k
        self.prediction_error = 0.0
        self.u = theta_m_rad
        return theta_m_rad

    def coast(self) -> float:
        """A tick whose sensors never came (link cut, lost frames): the undelayed model goes on
        with the held output, so its history stays aligned with the plant's ticks; F and D^α
        keep their memory (before the first step or while held: nothing to advance). Returns
        the held θm* [rad]."""
        if not self._started:
            return self.u
        n, i = self._n, self._i
        if self.gauge_noise is not None:
            self.gauge_noise.gap()
        self._y0h[i] = self._x2
        self._th[i] = self._th[i - 1]
        self._gh[i] = self._gh[i - 1]
        self._xh[i] = self._xh[i - 1]
        self._advance(self.u)
        if self._ref is not None:
            self._ymh[i] = self._ref.y_m
            self._ref.coast()
        self._i = i + 1 if i + 1 < n else 0
        return self.u
