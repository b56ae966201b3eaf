"""Bumpless take-over of the drive (DESIGN §3): the tip reference the controller core works to,
and whether the core tracks the held arm instead of closing the loop.

While the drive applies no set points (not ENABLED: before its first enable, after a watchdog
or following-error fault, in a controller that has just started) a closed loop would answer set
points that never moved the arm: its model runs away from the plant, and the set point it holds
when the drive enables is a step the drive faults on (FOLLOWING_ERROR) or throws the arm with.
So the core *tracks* meanwhile (ControllerCore.track): its set point is θm, where the drive holds
the arm, so that enabling moves nothing, and its model starts again at rest there at the first
step with the drive engaged. From there the reference goes to the operator's by a quintic blend
at ``speed_rad_s`` (an operator move of its own, which the supervisor identifies on); a gap below
``step_below_rad`` is taken at once and ``on_jump`` told (``jumped``): the supervisor's
take_over_reference, so that a few encoder LSB are not taken for an operator move. Before the
operator's first reference the arm is held where the controller found it. Angles [rad], Ts [s].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any


def quintic(x: float) -> float:
    """The rest-to-rest quintic 10x³ − 15x⁴ + 6x⁵ of the elapsed fraction x in [0, 1]."""
    return x**3 * (10 - 15 * x + 6 * x * x)


class TakeOver:
    """``reference(r_operator, engaged, theta_m)`` per step -> the core's tip reference [rad];
    ``tracking``: the drive is not engaged (the core is to track, not step)."""

    __slots__ = ("ts_s", "speed_rad_s", "step_below_rad", "on_jump", "value", "tracking",
                 "jumped", "_following", "_from", "_k", "_n")

    def __init__(self, ts_s: float, speed_rad_s: float, step_below_rad: float,
                 on_jump: Callable[[float], None] | None = None) -> None:
        if not (ts_s > 0.0 and speed_rad_s > 0.0 and step_below_rad >= 0.0):
            raise ValueError(f"takeover: ts_s = {ts_s}, speed_rad_s = {speed_rad_s} must be > 0 "
                             f"and step_below_rad = {step_below_rad} >= 0")
        self.ts_s, self.speed_rad_s, self.step_below_rad = ts_s, speed_rad_s, step_below_rad
        self.on_jump = on_jump  # called with the reference jumped to
        self.value = math.nan  # the reference the core works to
        self.tracking = True
        self.jumped = False  # this step's reference jumped to the operator's (a small gap)
        self._following = False  # value is the operator's reference, or blends into it
        self._from = 0.0
        self._k = self._n = 0  # blend: steps done, steps in all (0: none)

    @classmethod
    def from_config(cls, cfg: dict[str, Any], ts_s: float,
                    on_jump: Callable[[float], None] | None = None) -> TakeOver:
        """hil.toml controller.takeover_speed_rad_s; the gap taken at once is the supervisor's
        smallest motor excursion of a move (supervisor.min_motor_excursion_rad)."""
        return cls(ts_s, float(cfg["controller"]["takeover_speed_rad_s"]),
                   float(cfg["supervisor"]["min_motor_excursion_rad"]), on_jump)

    def reference(self, r_operator: float | None, engaged: bool, theta_m_rad: float) -> float:
        """This step's core reference [rad] from the operator's (None: none yet), whether the
        drive reports ENABLED, and θm [rad]."""
        self.jumped = False
        if self.value != self.value:
            self.value = theta_m_rad
        if not engaged:
            self.tracking, self._following, self._n = True, False, 0
            return self.value
        if self.tracking:  # engaged again: the model restarts at rest at θm
            self.tracking = False
            if r_operator is not None:
                self._begin(theta_m_rad, r_operator)
        elif not self._following and r_operator is not None:
            self._begin(self.value, r_operator)
        if not self._following or r_operator is None:
            return self.value
        if self._n:
            self._k += 1
            x = self._k / self._n
            if x < 1.0:
                self.value = self._from + quintic(x) * (r_operator - self._from)
                return self.value
            self._n = 0
        self.value = r_operator
        if self.jumped and self.on_jump is not None:
            self.on_jump(r_operator)
        return r_operator

    def _begin(self, start_rad: float, target_rad: float) -> None:
        """From ``start_rad`` to the operator's reference: at once when the gap is small, else
        by a blend of |gap| / speed (at least one step)."""
        self._following = True
        gap = abs(target_rad - start_rad)
        if gap < self.step_below_rad:
            self._n, self.jumped = 0, True
            return
        self._from, self._k = start_rad, 0
        self._n = max(1, math.ceil(gap / self.speed_rad_s / self.ts_s - 1e-9))
