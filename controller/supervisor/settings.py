"""What the supervisor reads from hil.toml and what it needs of the predictor (MATH.md §7, §9.5).

Units: angles [rad], torques [N·m], times [s], as in the key names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from controller.identify import IdentifySettings
from controller.tuning import Tunings


class Retunable(Protocol):
    """What the supervisor needs of the predictor (:class:`controller.smith.SmithPredictor`)."""

    params: Any
    prediction_error: float

    @property
    def requested(self) -> Any:
        """The params a pending retune will install, else ``params``."""

    def retune(
        self, omega: float, tau: float, mu: float, kd: float, alpha: float, k: float | None = None,
        tf: float | None = None, order: int | None = None,
        reference: tuple[float, float] | None = None,
    ) -> None: ...


@dataclass(frozen=True)
class RestartPolicy:
    """hil.toml [supervisor]: rest and maneuver detection, timeouts, prediction-error detector."""

    rest_s: float
    reference_deadband_rad: float
    rest_average_s: float
    onset_jitter_factor: float
    min_gauge_excursion_nm: float
    min_motor_excursion_rad: float
    lock_timeout_s: float
    restart_on_error: bool
    error_notch_q: float
    error_highpass_s: float
    error_lowpass_rad_s: float
    error_window_s: float
    error_threshold_rad: float
    error_holdoff_s: float
    error_kd_factor: float
    error_fit_skip_s: float
    error_min_motor_excursion_rad: float
    error_fit_max_rel_residual: float
    error_fit_reference_ratio: float
    error_fit_min_contrast: float
    monitor_rms_rad: float
    monitor_every_s: float
    monitor_window_s: float
    error_provisional_kd_factor: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> RestartPolicy:
        """Read the [supervisor] section of the parsed hil.toml."""
        s = cfg["supervisor"]
        return cls(**{name: s[name] for name in cls.__dataclass_fields__})


@dataclass(frozen=True)
class SupervisorSettings:
    """Everything the supervisor reads from hil.toml."""

    identify: IdentifySettings
    policy: RestartPolicy
    tuning: Tunings
    oe_max_rel_residual: float
    oe_history_transient_s: float
    adaptive: bool

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float | None = None) -> SupervisorSettings:
        """[estimator], [sentinel.*], [supervisor], [tuning] (and [tuning.prelock],
        smith.filter_tf_s), smith.adaptive; Ts [s] defaults to the rig tick."""
        extra = {} if ts_s is None else {"ts_s": ts_s}
        return cls(
            identify=IdentifySettings.from_config(cfg, **extra),
            policy=RestartPolicy.from_config(cfg),
            tuning=Tunings.from_config(cfg),
            oe_max_rel_residual=float(cfg["estimator"]["oe_max_rel_residual"]),
            oe_history_transient_s=float(cfg["estimator"]["oe_history_transient_s"]),
            adaptive=bool(cfg["smith"]["adaptive"]),
        )
