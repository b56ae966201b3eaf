"""Loading and validation of hil.toml (the single source of defaults) with --set overrides.

Every key of hil.toml has a rule here (the keys a fault changes at run time take the fault's range
from protocol.faults); a value that breaks its rule, is not finite, an unknown key or a missing
key raises ConfigError, whose message reads
``hil.toml: plant.payload_kg = -1: must be in [0.001, 10]``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from protocol.errors import MISSING, ConfigError
from protocol.faults import KINDS as FAULTS
from rig import defaults

DEFAULT_PATH = Path("hil.toml")
"""The working folder's configuration, used when there is one (else rig.defaults.CONFIG)."""

POS, NONNEG, FRACTION = ">0", ">=0", (0.0, 1.0)
LEAD_MARGIN_S = 0.004  # two ticks: how much further ahead than the playout lead a command lands
BUSES = ("udp_multicast", "socketcan", "virtual")

# key path -> (type, rule); rule: ">0", ">=0", (lo, hi) inclusive, a tuple of choices, or None.
RULES: dict[str, tuple[type, Any]] = {
    "rig.name": (str, "identifier"),
    "bus.interface": (str, BUSES),
    "bus.channel": (str, "nonempty"),
    "bus.port": (int, (1024, 65535)),
    "bus.bitrate": (int, (10_000, 1_000_000)),
    "bus.receive_buffer_kib": (int, (0, 65536)),
    "timing.watchdog_s": (float, (0.004, 10.0)),
    "timing.set_point_max_lead_s": (float, (0.004, 10.0)),
    "timing.sensor_stale_s": (float, (0.002, 10.0)),
    "timing.late_threshold_s": (float, (1e-6, 0.002)),
    "timing.spin_s": (float, (0.0, 0.002)),
    "timing.realtime_priority": (int, (0, 99)),
    "plant.length_m": (float, POS),
    "plant.stiffness_nm_per_rad": (float, POS),
    "plant.damping_ratio": (float, (0.0, 0.5)),
    "motor.inertia_kgm2": (float, POS),
    "motor.viscous_nms_per_rad": (float, NONNEG),
    "motor.coulomb_nm": (float, NONNEG),
    "motor.torque_constant_nm_per_v": (float, POS),
    "motor.gear_ratio": (float, POS),
    "motor.voltage_limit_v": (float, (0.1, 32.0)),
    "drive.mu_s": (float, (0.004, 1.0)),
    "drive.feedback_mu_s": (float, (0.001, 1.0)),
    "drive.friction_compensation": (float, (0.0, 1.0)),
    "drive.friction_velocity_rad_s": (float, (1e-4, 10.0)),
    "drive.integral_pole_rad_s": (float, NONNEG),
    "drive.travel_rad": (float, (0.01, 6.2832)),
    "drive.rate_limit_rad_s": (float, (0.1, 1.0e5)),
    "drive.implausible_fault_count": (int, (0, 1000)),
    "drive.following_error_rad": (float, (0.01, 100.0)),
    "encoder.lsb_rad": (float, (1e-5, 0.01)),
    "gauge.saturation_nm": (float, (0.01, 10.0)),
    "gauge.seed": (int, NONNEG),
    "link.endpoint": (str, "nonempty"),
    "link.seed": (int, NONNEG),
    "link.connect_timeout_s": (float, (0.01, 600.0)),
    "link.ack_timeout_s": (float, (0.01, 600.0)),
    "link.release_from": (str, ("stamp", "arrival")),
    "link.stamp_max_age_s": (float, (0.0, 5.0)),
    "link.playout_lead_s": (float, (0.0, 5.0)),
    "link.security.mode": (str, ("auto", "off", "tls-password", "mtls")),
    "link.security.ca_file": (str, None),
    "link.security.listen_cert_file": (str, None),
    "link.security.listen_key_file": (str, None),
    "link.security.connect_cert_file": (str, None),
    "link.security.connect_key_file": (str, None),
    "link.security.user": (str, None),
    "link.security.password": (str, None),
    "link.security.dictionary_file": (str, None),
    "link.security.keys_dir": (str, None),
    "link.security.console_identity": (str, "nonempty"),
    "link.security.controller_identity": (str, "nonempty"),
    "link.security.rig_identity": (str, "nonempty"),
    "gateway.spin_s": (float, (0.0, 0.002)),
    "gateway.realtime_priority": (int, (0, 99)),
    "estimator.delay_method": (str, ("exact", "pade")),
    "estimator.tau_max_s": (float, (0.01, 5.0)),
    "estimator.fit_every_ticks": (int, (1, 1000)),
    "controller.realtime_priority": (int, (0, 99)),
    "controller.kind": (str, ("builtin", "external", "python")),
    "controller.factory": (str, None),
    "controller.external_wait_s": (float, (1.0, 3600.0)),
    "controller.takeover_speed_rad_s": (float, (0.01, 100.0)),
    "sil.stall_rate_hz": (float, (0.0, 500.0)),
    "sil.stall_mean_s": (float, (0.0, 1.0)),
    "sil.first_tick": (int, NONNEG),
    "sweep.workers": (int, (0, 4096)),
    "sweep.scheduler_timeout_s": (float, (0.1, 600.0)),
    "sweep.stable_ripple_rad": (float, (1e-6, 10.0)),
    "estimator.fit_runner": (str, ("process", "thread", "inline")),
    "estimator.cond_max": (float, POS),
    "estimator.onset_threshold_lsb": (float, (0.5, 1000.0)),
    "estimator.frequency_start": (str, ("onset", "start")),
    "estimator.input_hold": (str, ("zoh", "foh")),
    "estimator.oe_max_rel_residual": (float, (1e-4, 1.0)),
    "estimator.oe_history_transient_s": (float, (0.0, 5.0)),
    "sentinel.omega.lambda1": (float, (1e-6, 1.0)),
    "sentinel.omega.lambda2": (float, (1e-6, 1.0)),
    "sentinel.omega.delta": (float, POS),
    "sentinel.tau.lambda1": (float, (1e-6, 1.0)),
    "sentinel.tau.lambda2": (float, (1e-6, 1.0)),
    "sentinel.tau.delta": (float, POS),
    "sentinel.tau.every_ticks": (int, (1, 1000)),
    "tuning.rule": (str, ("scaled", "paper")),
    "tuning.phase_margin_deg": (float, (1.0, 179.0)),
    "tuning.crossover_ratio": (float, (1.01, 10.0)),
    "tuning.paper_crossover_rad_s": (float, POS),
    "tuning.prelock.enabled": (bool, None),
    "tuning.prelock.phase_margin_deg": (float, (1.0, 179.0)),
    "tuning.prelock.crossover_ratio": (float, (1.01, 10.0)),
    "tuning.prelock.filter_tf_s": (float, (0.001, 10.0)),
    "tuning.prelock.filter_order": (int, (2, 3)),
    "tuning.prelock.reference_model": (bool, None),
    "fractional.band_low_rad_s": (float, POS),
    "fractional.band_high_rad_s": (float, POS),
    "fractional.order": (int, (1, 20)),
    "fractional.derivative_pole_rad_s": (float, POS),
    "smith.predictor": (str, ("filtered", "plain")),
    "smith.filter_tf_s": (float, POS),
    "smith.filter_order": (int, (2, 3)),
    "smith.output_noise_max_rad": (float, NONNEG),
    "smith.filter_rolloff_min_rad_s": (float, (1.0, 1.0e5)),
    "smith.gauge_noise_average_s": (float, (0.01, 600.0)),
    "smith.omega0_rad_s": (float, POS),
    "smith.tau0_s": (float, (0.0, 5.0)),
    "smith.mu0_s": (float, (0.0, 1.0)),
    "smith.k0_nm_per_rad": (float, POS),
    "smith.adaptive": (bool, None),
    "smith.max_delay_s": (float, (0.01, 10.0)),
    "smith.transfer_s": (float, (0.0, 10.0)),
    "supervisor.rest_s": (float, (0.01, 600.0)),
    "supervisor.reference_deadband_rad": (float, NONNEG),
    "supervisor.rest_average_s": (float, (0.002, 10.0)),
    "supervisor.onset_jitter_factor": (float, NONNEG),
    "supervisor.min_gauge_excursion_nm": (float, NONNEG),
    "supervisor.min_motor_excursion_rad": (float, NONNEG),
    "supervisor.lock_timeout_s": (float, (0.1, 60.0)),
    "supervisor.restart_on_error": (bool, None),
    "supervisor.error_notch_q": (float, (0.1, 100.0)),
    "supervisor.error_highpass_s": (float, (0.01, 100.0)),
    "supervisor.error_lowpass_rad_s": (float, (0.0, 1000.0)),
    "supervisor.error_window_s": (float, (0.002, 10.0)),
    "supervisor.error_threshold_rad": (float, POS),
    "supervisor.error_holdoff_s": (float, (0.0, 600.0)),
    "supervisor.error_kd_factor": (float, FRACTION),
    "supervisor.error_fit_skip_s": (float, (0.0, 10.0)),
    "supervisor.error_min_motor_excursion_rad": (float, NONNEG),
    "supervisor.error_fit_max_rel_residual": (float, (1e-4, 1.0)),
    "supervisor.error_fit_reference_ratio": (float, (1.0, 1000.0)),
    "supervisor.error_fit_min_contrast": (float, (0.0, 100.0)),
    "supervisor.monitor_rms_rad": (float, (0.0, 1.0)),
    "supervisor.monitor_every_s": (float, (0.002, 10.0)),
    "supervisor.monitor_window_s": (float, (0.1, 5.0)),
    "supervisor.error_provisional_kd_factor": (float, FRACTION),
}
RULES.update({kind.config_key: (float, (kind.low, kind.high)) for kind in FAULTS.values()
              if kind.config_key})
"""The keys a fault changes at run time take the fault's range (protocol.faults)."""
PATH_KEYS = tuple(k for k in RULES if k.startswith("link.security.")
                  and (k.endswith("_file") or k.endswith("_dir")))
"""File paths: relative ones are taken from the config file's folder (from the working
directory when given with --set); an empty one means unset."""


def locate(path: str | Path | None = None) -> Path:
    """The configuration file to use: ``path`` when given, else ./hil.toml when there is one,
    else the bundled defaults (rig.defaults.CONFIG)."""
    if path is not None:
        return Path(path)
    return DEFAULT_PATH if DEFAULT_PATH.is_file() else defaults.CONFIG


def origin(path: Path) -> str:
    """Where a configuration or scenario file came from, as a user reads it: ``bundled`` and its
    path for one of rig.defaults, else its path as given."""
    if path.absolute().parent in (defaults.FOLDER, defaults.SCENARIOS):
        return f"bundled {path.absolute()}"
    return str(path) if path.is_absolute() or path.parent != Path() else f"./{path}"


def load(path: str | Path | None = None, overrides: Iterable[str] = ()) -> dict[str, Any]:
    """Parse ``path`` (None: :func:`locate`), apply ``KEY=VALUE`` overrides, validate every key;
    returns a nested dict (PATH_KEYS made absolute)."""
    path = locate(path)
    source = path.name
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        rule = "file not found (use --config FILE)"
        raise ConfigError(source, "(file)", str(path), rule) from None
    except IsADirectoryError:
        raise ConfigError(source, "(file)", str(path), "is a folder, not a file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(source, "(file)", str(path), f"not valid TOML: {err}") from None
    _resolve_paths(data, path.resolve().parent)
    given = [apply_override(data, item) for item in overrides]
    validate(data, source, frozenset(given))
    _resolve_paths(data, Path.cwd())
    return data


def _resolve_paths(data: dict[str, Any], base: Path) -> None:
    """Make the relative, non-empty string values of PATH_KEYS absolute against ``base``."""
    for key in PATH_KEYS:
        *sections, leaf = key.split(".")
        node: Any = data
        for name in sections:
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(node, dict) and isinstance(node.get(leaf), str) and node[leaf].strip():
            node[leaf] = str((base / Path(node[leaf]).expanduser()).resolve())


def parse_override(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` as (key, value); VALUE is read as a TOML value, else as a string."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError("--set", item, text, "expected KEY=VALUE, e.g. plant.payload_kg=0.1")
    value = parse_value(text.strip())
    if key not in RULES:
        raise ConfigError("--set", key, value, "unknown key")
    return key, value


def apply_override(data: dict[str, Any], item: str) -> str:
    """Apply one ``KEY=VALUE`` override (:func:`parse_override`); returns its key."""
    key, value = parse_override(item)
    *sections, leaf = key.split(".")
    node = data
    for name in sections:
        node = node.setdefault(name, {})
    node[leaf] = value
    return key


def parse_value(text: str) -> Any:
    """A TOML scalar (number, bool, quoted string) or, failing that, the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def validate(data: dict[str, Any], source: str = "hil.toml",
             given: frozenset[str] = frozenset()) -> None:
    """Check types, ranges and choices of every key; reject unknown and missing keys. An error
    in a key of ``given`` (set with --set) names ``--set`` as its source."""
    flat = dict(_flatten(data))
    for key, value in flat.items():
        if key not in RULES:
            raise ConfigError(source, key, value, "unknown key")
    for key, (kind, rule) in RULES.items():
        value = flat.get(key, MISSING)
        if value is MISSING:
            raise ConfigError(source, key, MISSING, "missing key")
        _set(data, key, _check("--set" if key in given else source, key, value, kind, rule))
    _check_together(source, data)


def _check_together(source: str, data: dict[str, Any]) -> None:
    """Rules across keys."""
    ctl = data["controller"]
    if ctl["kind"] == "python" and not _factory_spec(ctl["factory"]):
        raise ConfigError(source, "controller.factory", ctl["factory"],
                          'must be "package.module:callable" when controller.kind = "python"')
    if data["tuning"]["prelock"]["enabled"] and data["smith"]["predictor"] == "plain":
        raise ConfigError(source, "tuning.prelock.enabled", True,
                          'needs smith.predictor = "filtered": the pre-lock tuning is robust '
                          "through F(s), and without F its D^alpha passes the gauge noise")
    lead, most = data["link"]["playout_lead_s"], data["timing"]["set_point_max_lead_s"]
    if lead + LEAD_MARGIN_S >= most:
        raise ConfigError(source, "link.playout_lead_s", lead,
                          f"must be < timing.set_point_max_lead_s - {LEAD_MARGIN_S:g} s "
                          f"({most - LEAD_MARGIN_S:g}): the drive drops commands due further "
                          "ahead, and one lands up to two ticks more ahead than the lead")


def _factory_spec(spec: str) -> bool:
    """``package.module:callable`` (dotted names on both sides of one colon)."""
    module, colon, name = spec.strip().partition(":")
    return bool(colon) and all(part.isidentifier() for part in (*module.split("."),
                                                                  *name.split(".")))


def _flatten(node: dict[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for name, value in node.items():
        key = f"{prefix}{name}"
        if isinstance(value, dict):
            yield from _flatten(value, key + ".")
        else:
            yield key, value


def _set(data: dict[str, Any], key: str, value: Any) -> None:
    *sections, leaf = key.split(".")
    for name in sections:
        data = data[name]
    data[leaf] = value


def _check(source: str, key: str, value: Any, kind: type, rule: Any) -> Any:
    coerced = _coerce(source, key, value, kind)
    problem = _rule_problem(coerced, rule)
    if problem:
        raise ConfigError(source, key, value, problem)
    return coerced


def _coerce(source: str, key: str, value: Any, kind: type) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, kind) and not (kind is not bool and isinstance(value, bool)):
        return value
    names = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}
    raise ConfigError(source, key, value, f"must be {names[kind]}")


def _rule_problem(value: Any, rule: Any) -> str | None:
    if isinstance(value, float) and not math.isfinite(value):
        return "must be a finite number"
    if rule is None:
        return None
    if rule == POS:
        return None if value > 0 else "must be > 0"
    if rule == NONNEG:
        return None if value >= 0 else "must be >= 0"
    if rule == "nonempty":
        return None if value.strip() else "must not be empty"
    if rule == "identifier":
        ok = value.replace("-", "").replace("_", "").isalnum()
        return None if ok else "must be letters, digits, '-' or '_'"
    if isinstance(rule, tuple) and isinstance(rule[0], str):
        return None if value in rule else "must be one of " + ", ".join(rule)
    lo, hi = rule
    return None if lo <= value <= hi else f"must be in [{lo:g}, {hi:g}]"
