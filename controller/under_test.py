"""The controller under test (``controller.kind``, DESIGN §6): flexhil's own (``builtin``) or a
user's Python object (``python``: ``controller.factory = "package.module:callable"``), behind the
interface the SIL loop and the bus controller process call each 2 ms tick.

A user's controller needs only ``step(r_rad, theta_m_rad, gauge_nm) -> theta_m_ref_rad``; an
optional ``telemetry() -> dict`` may give any of ControllerCore.TRACE_FIELDS (``omega_hat``,
``tau_hat``, ``omega_locked``, ``tau_locked``, ...). A lock is a rise of ``omega_locked`` or
``tau_locked``; a controller that reports no lock flags identifies nothing, and expectations on
identification are then skipped (rig.runs.metrics).
"""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path
from typing import Any

from controller.core import ControllerCore
from protocol.errors import ConfigError

KINDS = ("builtin", "external", "python")
LOCKS = (("omega", "omega_hat", "k_hat"), ("tau", "tau_hat", "mu_hat"))


class _NoSupervisor:
    """What the bus node asks of a supervisor, for a controller that has none: no delay fits."""

    inline_fit = True
    wants_fit = False

    def __init__(self) -> None:
        self.tick = 0  # ticks stepped or coasted (the core tick of a ControllerCore)

    def take_fit_job(self) -> None:
        return None

    def apply_fit_result(self, result: Any) -> None:
        """Nothing to apply: it never takes a fit job."""

    def take_over_reference(self, r_rad: float) -> None:
        """Nothing to tell: the user's controller sees the reference in each step."""


class PythonCore:
    """A user's controller object as a ControllerCore: ``step`` each tick with sensors; ticks
    without sensors are held (``coast``) or stepped on the caller's stand-ins (``fill``); lock
    events from the rises of its reported lock flags."""

    TRACE_FIELDS = ControllerCore.TRACE_FIELDS

    def __init__(self, user: Any) -> None:
        if not callable(getattr(user, "step", None)):
            raise TypeError(f"{type(user).__name__} has no step(r_rad, theta_m_rad, gauge_nm)")
        self.user = user
        self.supervisor = _NoSupervisor()
        self.lock_events: list[dict[str, Any]] = []
        self.restart_events: list[dict[str, Any]] = []
        self._u = math.nan
        self._tel: dict[str, Any] = {}
        self._telemetry = getattr(user, "telemetry", None)

    @property
    def tick(self) -> int:
        return self.supervisor.tick

    def step(self, r_tip_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """One tick with sensors -> the motor set point [rad] (nan: send nothing)."""
        self._u = float(self.user.step(r_tip_rad, theta_m_rad, gauge_nm))
        self.supervisor.tick += 1
        self._observe()
        return self._u

    def fill(self, r_tip_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """A tick whose sensors never came, on the caller's stand-ins (its output is not sent)."""
        held = self._u
        self.step(r_tip_rad, theta_m_rad, gauge_nm)
        self._u = held
        return held

    def coast(self, ticks: int = 1) -> float:
        """Ticks without sensors: the output is held."""
        self.supervisor.tick += ticks
        return self._u

    def hold(self) -> float:
        return self._u

    def _observe(self) -> None:
        """Read the user's telemetry and note each lock flag's rise as a lock event."""
        if self._telemetry is None:
            return
        tel = dict(self._telemetry())
        for kind, value, extra in LOCKS:
            flag = f"{kind}_locked"
            if tel.get(flag) and not self._tel.get(flag):
                self.lock_events.append({"kind": kind, "tick": self.tick,
                                         "value": float(tel.get(value, math.nan)),
                                         extra.split("_")[0]: float(tel.get(extra, math.nan))})
        self._tel = tel

    def trace_row(self) -> tuple[float, ...]:
        """TRACE_FIELDS of this tick: what the user reported, nan for the rest."""
        return tuple(float(self._tel.get(name, math.nan)) for name in self.TRACE_FIELDS)

    def telemetry(self) -> dict[str, Any]:
        return {**dict(zip(self.TRACE_FIELDS, self.trace_row(), strict=True)), **self._tel,
                "tick": self.tick, "u_rad": self._u}


def load_factory(spec: str, search: Path | None = None) -> Any:
    """The callable named by ``package.module:callable``, imported with ``search`` (default the
    working folder) first on the module path; ConfigError naming ``controller.factory``."""
    module_name, _, attr = spec.strip().partition(":")
    folder = str((search or Path.cwd()).resolve())
    if folder not in sys.path:
        sys.path.insert(0, folder)
    try:
        target: Any = importlib.import_module(module_name)
        for name in attr.split("."):
            target = getattr(target, name)
    except (ImportError, AttributeError) as err:
        raise ConfigError("hil.toml", "controller.factory", spec,
                          f"cannot be loaded ({type(err).__name__}: {err})") from None
    if not callable(target):
        raise ConfigError("hil.toml", "controller.factory", spec, "is not callable")
    return target


def build_core(cfg: dict[str, Any], ts_s: float | None = None,
               inline_fit: bool = True) -> ControllerCore | PythonCore:
    """The controller under test of a validated configuration (not for ``external``: that one
    is not flexhil's to run)."""
    kind = cfg["controller"]["kind"]
    if kind == "builtin":
        return ControllerCore.from_config(cfg, ts_s, inline_fit)
    if kind == "python":
        spec = cfg["controller"]["factory"]
        factory = load_factory(spec)
        try:
            return PythonCore(factory(cfg))
        except Exception as err:  # noqa: BLE001 - the user's code: tell what it raised
            raise ConfigError("hil.toml", "controller.factory", spec,
                              f"failed to build the controller ({type(err).__name__}: {err})"
                              ) from None
    raise ConfigError("hil.toml", "controller.kind", kind,
                      "an external controller runs on its own: use hil run (it waits for it)")
