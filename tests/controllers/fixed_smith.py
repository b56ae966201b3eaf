"""A user's Python controller (``controller.kind = "python"``): a fixed Smith predictor whose
model is the run's true plant and round trip, read from the configuration. It identifies
nothing, so it reports no lock flags."""

from __future__ import annotations

import copy
from typing import Any

from controller.smith import SmithPredictor
from emulator.plant import PlantParams
from protocol.timing import TS_S


def true_round_trip_s(cfg: dict[str, Any]) -> float:
    """Forward + return delay + one tick of transport [s] (rig.runs.sil)."""
    return cfg["link"]["forward_delay_s"] + cfg["link"]["return_delay_s"] + TS_S


class FixedSmith:
    """``step(r_rad, theta_m_rad, gauge_nm) -> theta_m_ref_rad`` with the true model."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        known = copy.deepcopy(cfg)
        known["smith"].update(tau0_s=true_round_trip_s(cfg),
                              omega0_rad_s=PlantParams.from_config(cfg).omega)
        self.smith = SmithPredictor.from_config(known)
        self.steps = 0

    def step(self, r_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        self.steps += 1
        return self.smith.step(r_rad, theta_m_rad, gauge_nm)

    def telemetry(self) -> dict[str, float]:
        return {"tip_estimate_rad": float(self.smith.y_meas)}


def make(cfg: dict[str, Any]) -> FixedSmith:
    """The factory named in ``controller.factory``."""
    return FixedSmith(cfg)
