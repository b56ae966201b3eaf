"""A user's Python controller that reports its identification: flexhil's own controller core
behind the plain ``step``/``telemetry`` interface (its delay fits inline, in the step), to show
that a Python controller's lock flags feed the identification metrics."""

from __future__ import annotations

from typing import Any

from controller.core import ControllerCore


class WrappedCore:
    def __init__(self, cfg: dict[str, Any]) -> None:
        self.core = ControllerCore.from_config(cfg, inline_fit=True)

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        return self.core.step(r_rad, theta_m_rad, gauge_nm)

    def telemetry(self) -> dict[str, Any]:
        return self.core.telemetry()


def make(cfg: dict[str, Any]) -> WrappedCore:
    return WrappedCore(cfg)
