"""Plant of MATH.md §1: flexible link (eq. 1) on a DC motor (eq. 2) closed by the drive's 2-DOF PID.

Everything is at the link side of the gearbox (n = gear_ratio): the motor-shaft data of Table I are
reflected as J_L = n²J, nu_L = n²nu, Gamma_c,L = n·Gamma_c, K_L = n·K. States (rad, rad/s):
x = [theta_m, omega_m, theta_t, omega_t, xi] with xi = ∫(theta_m* − theta_m) dt the PID integrator.

    J_L·omega_m' = K_L·u − nu_L·omega_m − Gamma_c,L·sgn(omega_m) − Gamma
    m·l²·omega_t' = Gamma,   Gamma = k(theta_m − theta_t) + c(omega_m − omega_t)   [N·m]
    u = Kp(b·theta_m* − theta_m) + Ki·xi − Kv·omega_m                               [V]

The gains place the closed motor loop at J_L(s + 1/mu)²(s + p), so theta_m/theta_m* = 1/(1+mu·s)²
exactly for the linear part (Gamma and friction act as disturbances that the loop rejects).

Integration: exact discretisation (matrix exponential) over each 2 ms tick with the set point held
(ZOH, as the drive applies the newest set point at each tick) and the Coulomb torque held. The
linear dynamics are then exact at any tick length; only friction switching is resolved to a tick:
a velocity sign change ends the tick at rest, and a motor at rest stays stuck while the torque on it
is within Gamma_c,L (stick-slip). Voltage saturation switches to open-loop voltage with the
integrator frozen (anti-windup) for that tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

THETA_M, OMEGA_M, THETA_T, OMEGA_T, XI = range(5)


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters (SI units, see hil.toml [plant], [motor], [drive])."""

    payload_kg: float
    length_m: float
    stiffness_nm_per_rad: float
    damping_ratio: float
    inertia_kgm2: float
    viscous_nms_per_rad: float
    coulomb_nm: float
    torque_constant_nm_per_v: float
    gear_ratio: float
    voltage_limit_v: float
    mu_s: float
    integral_pole_rad_s: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> PlantParams:
        """Build from a validated hil.toml dict."""
        return cls(**cfg["plant"], **cfg["motor"], **cfg["drive"])

    @property
    def link_inertia(self) -> float:
        """m·l² [kg·m²]."""
        return self.payload_kg * self.length_m**2

    @property
    def omega(self) -> float:
        """Clamped-base vibration frequency sqrt(k/(m·l²)) [rad/s]."""
        return math.sqrt(self.stiffness_nm_per_rad / self.link_inertia)

    @property
    def link_damping(self) -> float:
        """c = 2·zeta·sqrt(k·m·l²) [N·m·s/rad]."""
        return 2 * self.damping_ratio * math.sqrt(self.stiffness_nm_per_rad * self.link_inertia)

    @property
    def reflected(self) -> tuple[float, float, float, float]:
        """(J_L, nu_L, Gamma_c,L, K_L) at the link side of the gearbox."""
        n = self.gear_ratio
        return (n * n * self.inertia_kgm2, n * n * self.viscous_nms_per_rad,
                n * self.coulomb_nm, n * self.torque_constant_nm_per_v)


@dataclass(frozen=True)
class DriveGains:
    """2-DOF PID: Kp [V/rad], Ki [V/(rad·s)], Kv [V·s/rad], set-point weight b."""

    kp: float
    ki: float
    kv: float
    b: float


def drive_gains(p: PlantParams) -> DriveGains:
    """Gains giving the closed motor loop J_L(s+1/mu)²(s+p) and theta_m/theta_m* = 1/(1+mu·s)²."""
    j, nu, _, k_l = p.reflected
    mu, pole = p.mu_s, p.integral_pole_rad_s
    kv = (j * (2 / mu + pole) - nu) / k_l
    kp = j * (1 / mu**2 + 2 * pole / mu) / k_l
    ki = j * pole / (mu**2 * k_l)
    return DriveGains(kp=kp, ki=ki, kv=kv, b=1 / (1 + 2 * pole * mu))


class FlexibleLinkPlant:
    """The plant advanced one tick at a time; ``step(theta_m_ref)`` applies a held set point."""

    def __init__(self, params: PlantParams, ts_s: float) -> None:
        self.ts_s = ts_s
        self.x = np.zeros(5)
        self.saturated = False
        self.stuck = True
        self._configure(params)

    def _configure(self, params: PlantParams) -> None:
        self.params = params
        self.gains = drive_gains(params)
        self._modes = {name: _discretise(a, b, self.ts_s)
                       for name, (a, b) in _systems(params, self.gains).items()}

    def set_payload(self, payload_kg: float) -> None:
        """Change the tip mass at run time (the state is kept)."""
        self._configure(_replace(self.params, payload_kg=payload_kg))

    def set_params(self, **changes: float) -> None:
        """Change any physical parameter at run time (the state is kept)."""
        self._configure(_replace(self.params, **changes))

    def reset(self, theta_m_rad: float = 0.0) -> None:
        """Put the arm at rest, undeflected, at ``theta_m_rad``."""
        self.x = np.array([theta_m_rad, 0.0, theta_m_rad, 0.0, 0.0])
        self.stuck = True

    @property
    def theta_m(self) -> float:
        """Motor angle at the link side [rad]."""
        return float(self.x[THETA_M])

    @property
    def theta_t(self) -> float:
        """Tip angle [rad]."""
        return float(self.x[THETA_T])

    @property
    def gauge_torque(self) -> float:
        """True coupling torque Gamma at the base of the link [N·m]."""
        p, x = self.params, self.x
        return p.stiffness_nm_per_rad * (x[THETA_M] - x[THETA_T]) + p.link_damping * (
            x[OMEGA_M] - x[OMEGA_T])

    def voltage(self, theta_m_ref: float) -> float:
        """Unsaturated drive voltage for set point ``theta_m_ref`` in the present state [V]."""
        g, x = self.gains, self.x
        return g.kp * (g.b * theta_m_ref - x[THETA_M]) + g.ki * x[XI] - g.kv * x[OMEGA_M]

    def step(self, theta_m_ref: float) -> None:
        """Advance one tick with the set point ``theta_m_ref`` [rad] held."""
        p = self.params
        _, _, coulomb, k_l = p.reflected
        u = self.voltage(theta_m_ref)
        self.saturated = abs(u) > p.voltage_limit_v
        if self.saturated:
            u_sat = math.copysign(p.voltage_limit_v, u)
            drive_torque = k_l * u_sat - self.gauge_torque
            mode, first = "saturated", u_sat
        else:
            drive_torque = k_l * u - self.gauge_torque
            mode, first = "closed", theta_m_ref
        omega_m = self.x[OMEGA_M]
        if omega_m == 0.0 and abs(drive_torque) <= coulomb:
            mode += "_stuck"
            friction = 0.0
        else:
            direction = omega_m if omega_m != 0.0 else drive_torque
            friction = -math.copysign(coulomb, direction)
        phi, gam = self._modes[mode]
        new = phi @ self.x + gam @ np.array([first, friction])
        if omega_m != 0.0 and new[OMEGA_M] * omega_m < 0.0:
            new[OMEGA_M] = 0.0
        self.x = new
        self.stuck = new[OMEGA_M] == 0.0


def _systems(p: PlantParams, g: DriveGains) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Continuous (A, B) of each mode; inputs are [set point or voltage, friction torque]."""
    j, nu, _, k_l = p.reflected
    k, c, it = p.stiffness_nm_per_rad, p.link_damping, p.link_inertia
    link = np.zeros((5, 5))
    link[THETA_M, OMEGA_M] = 1.0
    link[THETA_T, OMEGA_T] = 1.0
    link[OMEGA_M, [THETA_M, OMEGA_M, THETA_T, OMEGA_T]] = [-k / j, -(nu + c) / j, k / j, c / j]
    link[OMEGA_T, [THETA_M, OMEGA_M, THETA_T, OMEGA_T]] = [k / it, c / it, -k / it, -c / it]
    closed = link.copy()
    closed[OMEGA_M, THETA_M] -= k_l * g.kp / j
    closed[OMEGA_M, OMEGA_M] -= k_l * g.kv / j
    closed[OMEGA_M, XI] += k_l * g.ki / j
    closed[XI, THETA_M] = -1.0
    b_closed = np.zeros((5, 2))
    b_closed[OMEGA_M] = [k_l * g.kp * g.b / j, 1.0 / j]
    b_closed[XI, 0] = 1.0
    b_open = np.zeros((5, 2))
    b_open[OMEGA_M] = [k_l / j, 1.0 / j]
    systems = {"closed": (closed, b_closed), "saturated": (link, b_open)}
    for name, (a, b) in list(systems.items()):
        a_stuck, b_stuck = a.copy(), b.copy()
        a_stuck[[THETA_M, OMEGA_M]] = 0.0
        b_stuck[[THETA_M, OMEGA_M]] = 0.0
        systems[name + "_stuck"] = (a_stuck, b_stuck)
    return systems


def _discretise(a: np.ndarray, b: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation: x[k+1] = Phi·x[k] + Gamma·w[k]."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    e = expm(aug * ts)
    return e[:n, :n], e[:n, n:]


def _replace(params: PlantParams, **changes: float) -> PlantParams:
    from dataclasses import replace

    return replace(params, **changes)
