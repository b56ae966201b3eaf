"""Offline identification of a whole trace (MATH.md §3–§5, §8): ω, k, τ, μ with their sentinels.

Inputs are sampled at ``ts_s``: t [s], θm* = theta_ref [rad], θm [rad], Γ̂ = gauge [N·m]. Replays
the trace tick by tick through the same per-tick code the controller runs:

* the delay estimator (``delay_method``) from the trace start (the rig is at rest there), fitted
  every ``fit_every_ticks``, its latest estimate offered to the τ sentinel; μ is the μ̂ of the
  estimate that locked τ;
* estimator 2 started at motion onset (first |θm − θm(0)| > ``onset_threshold_lsb`` LSB) by
  default, which is how MATH.md §8 reports its figures (noise-free: sentinel 0.486 s after onset
  at −0.013 %); ``frequency_start = "start"`` starts it at the first sample instead (faster lock,
  0.29 s). k is the k̂ of the estimate that locked ω. Each estimator stops when its sentinel
  latches (MATH.md §5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from controller.estimator_delay import INVALID as DELAY_INVALID
from controller.estimator_delay import make_delay_estimator
from controller.estimator_frequency import FrequencyEstimator
from controller.sentinel import Sentinel

# settings field -> hil.toml key path (ts_s comes from protocol/flexhil.dbc via protocol.timing)
_CONFIG_KEYS = {
    "delay_method": "estimator.delay_method",
    "tau_max_s": "estimator.tau_max_s",
    "fit_every_ticks": "estimator.fit_every_ticks",
    "cond_max": "estimator.cond_max",
    "onset_threshold_lsb": "estimator.onset_threshold_lsb",
    "frequency_start": "estimator.frequency_start",
    "input_hold": "estimator.input_hold",
    "oe_max_rel_residual": "estimator.oe_max_rel_residual",
    "mu0_s": "smith.mu0_s",
    "encoder_lsb_rad": "encoder.lsb_rad",
}


@dataclass(frozen=True)
class SentinelSettings:
    """MATH.md §5 sentinel parameters; every_ticks is the decimation."""

    lambda1: float
    lambda2: float
    delta: float
    every_ticks: int = 1

    def build(self) -> Sentinel:
        """A fresh sentinel with these settings."""
        return Sentinel(self.lambda1, self.lambda2, self.delta, self.every_ticks)


@dataclass(frozen=True)
class IdentifySettings:
    """Settings of :func:`identify`, normally built from hil.toml by :meth:`from_config`."""

    ts_s: float
    delay_method: str
    tau_max_s: float
    fit_every_ticks: int
    cond_max: float
    onset_threshold_lsb: float
    frequency_start: str
    input_hold: str
    oe_max_rel_residual: float
    mu0_s: float
    encoder_lsb_rad: float
    omega_sentinel: SentinelSettings
    tau_sentinel: SentinelSettings

    def __post_init__(self) -> None:
        if self.frequency_start not in ("onset", "start"):
            raise ValueError(
                "estimator.frequency_start must be 'onset' or 'start', "
                f"got {self.frequency_start!r}"
            )
        if self.fit_every_ticks < 1:
            raise ValueError(f"estimator.fit_every_ticks must be >= 1, got {self.fit_every_ticks}")

    @property
    def onset_threshold_rad(self) -> float:
        """Motion-onset gate |θm − θm(0)| [rad]."""
        return self.onset_threshold_lsb * self.encoder_lsb_rad

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], **overrides: Any) -> IdentifySettings:
        """Build from a parsed hil.toml dict; ``overrides`` (by field name) win over the file.

        A key in neither raises KeyError naming its hil.toml path. ts_s defaults to the rig tick
        of protocol.timing (the DBC cycle time of SYNC).
        """
        values: dict[str, Any] = {}
        if "ts_s" in overrides:
            values["ts_s"] = float(overrides["ts_s"])
        else:
            from protocol.timing import TS_S

            values["ts_s"] = TS_S
        for name, path in _CONFIG_KEYS.items():
            values[name] = overrides[name] if name in overrides else _lookup(cfg, path)
        for name, section, every_key in (
            ("omega_sentinel", "sentinel.omega", None),
            ("tau_sentinel", "sentinel.tau", "every_ticks"),
        ):
            if name in overrides:
                values[name] = overrides[name]
                continue
            sec = _lookup(cfg, section)
            every = int(_lookup(cfg, f"{section}.{every_key}")) if every_key else 1
            values[name] = SentinelSettings(
                float(sec["lambda1"]), float(sec["lambda2"]), float(sec["delta"]), every
            )
        unknown = set(overrides) - {f.name for f in fields(cls)}
        if unknown:
            raise KeyError(f"unknown identify setting(s): {sorted(unknown)}")
        return cls(**values)


def _lookup(cfg: Mapping[str, Any], path: str) -> Any:
    node: Any = cfg
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise KeyError(f"hil.toml key {path!r} is missing (pass it explicitly)")
        node = node[part]
    return node


def motion_onset(theta_m: Sequence[float], threshold_rad: float) -> int | None:
    """Index of the first sample with |θm − θm(0)| > threshold, None if the motor never moves."""
    dev = np.abs(np.asarray(theta_m, dtype=float) - float(theta_m[0]))
    idx = np.flatnonzero(dev > threshold_rad)
    return int(idx[0]) if idx.size else None


def _lock(value: float | None, at: float | None) -> dict[str, float | None]:
    return {"value": value, "converged_at": at}


def identify(
    t: Sequence[float],
    theta_ref: Sequence[float],
    theta_m: Sequence[float],
    gauge: Sequence[float],
    settings: IdentifySettings,
) -> dict[str, Any]:
    """Identify ω [rad/s], k [N·m/rad], τ [s], μ [s] of a trace; see the module docstring.

    Returns {"omega"|"k"|"tau"|"mu": {"value", "converged_at"}} (None, None when never locked),
    "onset_s", "fit_cost_s" (durations of the delay fits) and "history" (per-sample arrays: t,
    omega, k, omega_valid, omega_ratio, tau, mu, tau_valid, tau_ratio; nan where not running).
    """
    t_arr = np.asarray(t, dtype=float)
    n = len(t_arr)
    if not (len(theta_ref) == len(theta_m) == len(gauge) == n) or n == 0:
        raise ValueError("t, theta_ref, theta_m and gauge must be non-empty and of equal length")
    s = settings
    delay = make_delay_estimator(
        s.delay_method, s.ts_s, s.onset_threshold_rad, tau_max=s.tau_max_s, mu0=s.mu0_s,
        cond_max=s.cond_max, input_hold=s.input_hold,
        noise_std_rad=s.encoder_lsb_rad / math.sqrt(12.0),
        max_rel_residual=s.oe_max_rel_residual,
    )
    freq = FrequencyEstimator(s.ts_s, s.cond_max)
    sent_w = s.omega_sentinel.build()
    sent_tau = s.tau_sentinel.build()
    onset = motion_onset(theta_m, s.onset_threshold_rad)
    f_start = 0 if s.frequency_start == "start" else onset
    hist = {key: np.full(n, np.nan) for key in ("omega", "k", "omega_ratio", "tau", "mu",
                                                "tau_ratio")}
    hist["omega_valid"] = np.zeros(n, dtype=bool)
    hist["tau_valid"] = np.zeros(n, dtype=bool)
    out = {key: _lock(None, None) for key in ("omega", "k", "tau", "mu")}
    d_est = DELAY_INVALID
    for i in range(n):
        tr, tm, ga = float(theta_ref[i]), float(theta_m[i]), float(gauge[i])
        if not sent_tau.converged:
            delay.update(tr, tm)
            if i % s.fit_every_ticks == 0:
                d_est = delay.fit()
            st = sent_tau.update(d_est.tau, d_est.valid)
            hist["tau"][i], hist["mu"][i] = d_est.tau, d_est.mu
            hist["tau_valid"][i], hist["tau_ratio"][i] = d_est.valid, st.ratio
            if st.converged:
                out["tau"] = _lock(st.value, float(t_arr[i]))
                out["mu"] = _lock(d_est.mu, float(t_arr[i]))
        if f_start is not None and i >= f_start and not sent_w.converged:
            f_est = freq.update(tm, ga)
            st = sent_w.update(f_est.omega, f_est.valid)
            hist["omega"][i], hist["k"][i] = f_est.omega, f_est.k
            hist["omega_valid"][i], hist["omega_ratio"][i] = f_est.valid, st.ratio
            if st.converged:
                out["omega"] = _lock(st.value, float(t_arr[i]))
                out["k"] = _lock(f_est.k, float(t_arr[i]))
        if sent_tau.converged and sent_w.converged:
            break
    hist["t"] = t_arr
    out["onset_s"] = None if onset is None else float(t_arr[onset])
    out["fit_cost_s"] = list(delay.fit_durations_s)
    out["history"] = hist
    return out
