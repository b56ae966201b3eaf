"""A user's Python controller that raises at its first step: a sweep cell that fails."""

from __future__ import annotations

from typing import Any


class Raising:
    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        raise ZeroDivisionError("the controller under test divided by zero")


def make(cfg: dict[str, Any]) -> Raising:
    return Raising()
