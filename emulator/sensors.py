"""Sensor models: the incremental encoder and the strain-gauge amplifier (MATH.md §1, §4).

Encoder: theta_m quantised to its resolution (floor to whole counts, as an incremental counter).
Gauge: Gamma_hat = Gamma + offset + drift·t + white noise, clipped at the amplifier full scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Encoder:
    """Incremental encoder at the link side with resolution ``lsb_rad`` [rad]."""

    lsb_rad: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> Encoder:
        return cls(lsb_rad=cfg["encoder"]["lsb_rad"])

    def read(self, theta_m_rad: float) -> float:
        """The measured angle: whole counts times the resolution [rad]."""
        return math.floor(theta_m_rad / self.lsb_rad + 1e-9) * self.lsb_rad


class GaugeAmplifier:
    """Strain-gauge amplifier with offset chi [N·m], drift [N·m/s], noise std [N·m], saturation."""

    def __init__(self, offset_nm: float, drift_nm_per_s: float, noise_std_nm: float,
                 saturation_nm: float, seed: int) -> None:
        self.offset_nm = offset_nm
        self.drift_nm_per_s = drift_nm_per_s
        self.noise_std_nm = noise_std_nm
        self.saturation_nm = saturation_nm
        self._rng = np.random.default_rng(seed)
        self._noise: list[float] = []  # a block of standard normal draws, as floats
        self._next = 0

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> GaugeAmplifier:
        return cls(**cfg["gauge"])

    def advance(self, dt_s: float) -> None:
        """Let the offset drift for ``dt_s`` seconds."""
        self.offset_nm += self.drift_nm_per_s * dt_s

    def read(self, gamma_nm: float) -> tuple[float, bool]:
        """(Gamma_hat [N·m], saturated) for the true coupling torque ``gamma_nm``."""
        i = self._next
        if i < len(self._noise):  # _draw, without the call
            self._next = i + 1
            draw = self._noise[i]
        else:
            draw = self._draw()
        value = gamma_nm + self.offset_nm + self.noise_std_nm * draw
        if abs(value) >= self.saturation_nm:
            return math.copysign(self.saturation_nm, value), True
        return value, False

    def skip(self, reads: int) -> None:
        """Pass over the noise of ``reads`` reads: an amplifier that has read once a tick since
        an earlier tick 0."""
        for _ in range(reads):
            self._draw()

    def _draw(self) -> float:
        if self._next >= len(self._noise):
            self._noise = self._rng.standard_normal(4096).tolist()
            self._next = 0
        self._next += 1
        return self._noise[self._next - 1]
