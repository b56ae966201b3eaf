"""A user's Python controller (``controller.kind = "python"``, DESIGN §6) behind the interface
of flexhil's ControllerCore, which the SIL loop and the bus controller process call each 2 ms
tick (rig.under_test loads it).

A user's controller needs only ``step(r_rad, theta_m_rad, gauge_nm) -> theta_m_ref_rad``; an
optional ``telemetry() -> dict`` may give any of ControllerCore.TRACE_FIELDS (``omega_hat``,
``tau_hat``, ``omega_locked``, ``tau_locked``, ...). A lock is a rise of ``omega_locked`` or
``tau_locked``, valued with the estimates of the next step (where a retune shows, as in flexhil's
own record: rig.runs.merge.events_from_trace); a controller that reports no lock flags
identifies nothing, and expectations on identification are then skipped (rig.runs.metrics).
"""

from __future__ import annotations

import math
from typing import Any

from controller.core import ControllerCore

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
        self._rising: list[dict[str, Any]] = []  # locks of the last step, valued at the next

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

    def track(self, r_tip_rad: float, theta_m_rad: float, gauge_nm: float) -> float:
        """A tick with the drive applying no set points: the user's controller steps as usual
        (its time axis goes on) and θm, where the drive holds the arm, is sent instead of its
        output, so that enabling the drive moves nothing (controller.takeover)."""
        self.step(r_tip_rad, theta_m_rad, gauge_nm)
        self._u = theta_m_rad
        return theta_m_rad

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
        for event in self._rising:  # the values of a lock are those of the step after its rise
            event.update(_lock_values(event["kind"], tel))
        self._rising = []
        for kind, _, _ in LOCKS:
            flag = f"{kind}_locked"
            if tel.get(flag) and not self._tel.get(flag):
                # the tick of the step just made (ticks count from 0, as the core's do)
                event = {"kind": kind, "tick": self.tick - 1, **_lock_values(kind, tel)}
                self.lock_events.append(event)
                self._rising.append(event)
        self._tel = tel

    def trace_row(self) -> tuple[float, ...]:
        """TRACE_FIELDS of this tick: what the user reported, nan for the rest."""
        return tuple(float(self._tel.get(name, math.nan)) for name in self.TRACE_FIELDS)

    def telemetry(self) -> dict[str, Any]:
        return {**dict(zip(self.TRACE_FIELDS, self.trace_row(), strict=True)), **self._tel,
                "tick": self.tick, "u_rad": self._u}


def _lock_values(kind: str, tel: dict[str, Any]) -> dict[str, float]:
    """A lock's value and companion (omega: k, tau: mu) from a telemetry dict (nan: absent)."""
    _, value, extra = next(lock for lock in LOCKS if lock[0] == kind)
    return {"value": float(tel.get(value, math.nan)),
            extra.split("_")[0]: float(tel.get(extra, math.nan))}
