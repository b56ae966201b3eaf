"""Plant of MATH.md §1: flexible link (eq. 1) on a DC motor (eq. 2) closed by the drive's 2-DOF PID.

Everything is at the link side of the gearbox (n = gear_ratio): the motor-shaft data of Table I are
reflected as J_L = n²J, nu_L = n²nu, Gamma_c,L = n·Gamma_c, K_L = n·K. States (rad, rad/s):
x = [theta_m, omega_m, theta_t, omega_t, xi, f1, f2]: xi = ∫(r_f − theta_m) dt is the PID
integrator, (f1, f2) the states of the set-point prefilter.

    J_L·omega_m' = K_L·u − nu_L·omega_m − Gamma_c,L·sgn(omega_m) − Gamma
    m·l²·omega_t' = Gamma,   Gamma = k(theta_m − theta_t) + c(omega_m − omega_t)   [N·m]
    u = Kp(b·r_f − theta_m) + Ki·xi − Kv·omega_m + u_ff                             [V]
    r_f = ((1 + mu_f·s)/(1 + mu·s))² theta_m*                                        [rad]
    u_ff = c_f·(Gamma_c,L/K_L)·tanh(f2/v_ff)   friction feed-forward on the prefiltered set-point
                                               velocity f2 (smooth: gauge noise in theta_m* is
                                               filtered out before it can flip the sign)

The 2-DOF drive: the feedback gains place the motor loop at J_L(s + 1/mu_f)²(s + p), stiff against
the link torque and friction (mu_f < mu), and the prefilter turns that into theta_m/theta_m* =
1/(1 + mu·s)² = M(s) exactly for the linear part.

Integration: exact discretisation (matrix exponential) over each 2 ms tick with the set point held
(ZOH, as the drive applies the newest set point at each tick) and the Coulomb torque held. The
linear dynamics are then exact at any tick length; only friction switching is resolved to a tick:
a velocity sign change ends the tick at rest, and a motor at rest stays stuck while the torque on it
is within Gamma_c,L (stick-slip). Voltage saturation switches to open-loop voltage with the
integrator frozen (anti-windup) for that tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from protocol.scipy_c import expm

THETA_M, OMEGA_M, THETA_T, OMEGA_T, XI, F1, F2 = range(7)
N_STATES = 7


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
    feedback_mu_s: float
    integral_pole_rad_s: float
    friction_compensation: float
    friction_velocity_rad_s: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> PlantParams:
        """Build from a validated hil.toml dict."""
        given = {**cfg["plant"], **cfg["motor"], **cfg["drive"]}
        return cls(**{name: given[name] for name in cls.__dataclass_fields__})

    @property
    def link_inertia(self) -> float:
        """m·l² [kg·m²]."""
        return self.payload_kg * self.length_m**2

    @property
    def omega(self) -> float:
        """Clamped-base vibration frequency sqrt(k/(m·l²)) [rad/s] at this payload."""
        return float(self.omega_at(np.array([self.payload_kg]))[0])

    def omega_at(self, payload_kg: np.ndarray) -> np.ndarray:
        """Clamped-base vibration frequency sqrt(k/(m·l²)) [rad/s] at each tip mass of
        ``payload_kg`` [kg] (an array: the truth of a recorded trace)."""
        return np.sqrt(self.stiffness_nm_per_rad / (payload_kg * self.length_m**2))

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
    """2-DOF PID: Kp [V/rad], Ki [V/(rad·s)], Kv [V·s/rad], set-point weight b; prefilter
    r_f = c0·f1 + c1·f2 + d·r with f1 = r/(1 + mu·s)², f2 = f1'."""

    kp: float
    ki: float
    kv: float
    b: float
    c0: float
    c1: float
    d: float


def drive_gains(p: PlantParams) -> DriveGains:
    """Feedback loop J_L(s+1/mu_f)²(s+p) and prefilter ((1+mu_f s)/(1+mu s))²: theta_m/r = M."""
    j, nu, _, k_l = p.reflected
    mu, mf, pole = p.mu_s, p.feedback_mu_s, p.integral_pole_rad_s
    kv = (j * (2 / mf + pole) - nu) / k_l
    kp = j * (1 / mf**2 + 2 * pole / mf) / k_l
    ki = j * pole / (mf**2 * k_l)
    d = (mf / mu) ** 2
    return DriveGains(kp=kp, ki=ki, kv=kv, b=1 / (1 + 2 * pole * mf),
                      c0=1 - d, c1=2 * mf - 2 * mu * d, d=d)


class FlexibleLinkPlant:
    """The plant advanced one tick at a time; ``step(theta_m_ref)`` applies a held set point."""

    _x_floats: list[float] | None

    def __init__(self, params: PlantParams, ts_s: float) -> None:
        self.ts_s = ts_s
        self.x = np.zeros(N_STATES)
        self.saturated = False
        self.stuck = True
        self._configure(params)

    def _configure(self, params: PlantParams) -> None:
        self.params = params
        self.gains = g = drive_gains(params)
        self._pid_gains = (g.kp, g.ki, g.kv, g.b, g.c0, g.c1, g.d)
        # [Phi | Gamma] of each mode by (saturated, stuck), applied to
        # [x; set point, voltage, held torque]
        modes = {name: np.hstack(_discretise(a, b, self.ts_s))
                 for name, (a, b) in _systems(params, self.gains).items()}
        self._modes = {(saturated, stuck): modes[name + ("_stuck" if stuck else "")]
                       for saturated, name in ((False, "closed"), (True, "saturated"))
                       for stuck in (False, True)}
        self._w = np.zeros(N_STATES + 3)  # [x; set point, voltage, held torque] of a step
        self._w_x = self._w[:N_STATES]  # its state part, a view (filled with [...] =: fastest)
        self._limit_v = params.voltage_limit_v
        _, _, self._coulomb, self._k_l = params.reflected
        self._k, self._c = params.stiffness_nm_per_rad, params.link_damping
        self._ff = params.friction_compensation * self._coulomb / self._k_l
        self._ff_v = params.friction_velocity_rad_s

    def set_payload(self, payload_kg: float) -> None:
        """Change the tip mass at run time (the state is kept)."""
        self._configure(replace(self.params, payload_kg=payload_kg))

    def set_params(self, **changes: float) -> None:
        """Change any physical parameter at run time (the state is kept)."""
        self._configure(replace(self.params, **changes))

    @property
    def x(self) -> np.ndarray:
        """The state [rad, rad/s] (module docstring). The array may be changed in place: reading
        it drops the floats kept of it."""
        self._x_floats = None
        return self._x

    @x.setter
    def x(self, value: np.ndarray) -> None:
        self._x, self._x_floats = value, None

    def _floats(self) -> list[float]:
        """The state as floats: one x.tolist() per step, however often it is read."""
        x: list[float] | None = self._x_floats
        if x is None:
            x = self._x_floats = self._x.tolist()
        return x

    def reset(self, theta_m_rad: float = 0.0) -> None:
        """Put the arm at rest, undeflected, at ``theta_m_rad`` (the prefilter settled there)."""
        self.x = np.zeros(N_STATES)
        self.x[[THETA_M, THETA_T, F1]] = theta_m_rad
        self.stuck = True

    @property
    def theta_m(self) -> float:
        """Motor angle at the link side [rad]."""
        return self._floats()[THETA_M]

    @property
    def theta_t(self) -> float:
        """Tip angle [rad]."""
        return self._floats()[THETA_T]

    @property
    def gauge_torque(self) -> float:
        """True coupling torque Gamma at the base of the link [N·m]."""
        return self._coupling(self._floats())

    def readings(self) -> tuple[float, float, float]:
        """(theta_m [rad], theta_t [rad], Gamma [N·m]) of the present state in one read: what a
        loop that needs all three each tick calls instead of the properties."""
        x = self._floats()
        return x[THETA_M], x[THETA_T], self._coupling(x)

    def voltage(self, theta_m_ref: float) -> float:
        """Unsaturated drive voltage for set point ``theta_m_ref`` in the present state [V]."""
        x = self._floats()
        return self._pid(x, theta_m_ref) + self._feedforward(x)

    def feedforward(self) -> float:
        """Friction feed-forward voltage u_ff [V], held over the tick."""
        return self._feedforward(self._floats())

    # the state as a list of floats (_floats): one read of the array per tick

    def _coupling(self, x: list[float]) -> float:
        return self._k * (x[THETA_M] - x[THETA_T]) + self._c * (x[OMEGA_M] - x[OMEGA_T])

    def _pid(self, x: list[float], theta_m_ref: float) -> float:
        kp, ki, kv, b, c0, c1, d = self._pid_gains
        r_f = c0 * x[F1] + c1 * x[F2] + d * theta_m_ref
        return kp * (b * r_f - x[THETA_M]) + ki * x[XI] - kv * x[OMEGA_M]

    def _feedforward(self, x: list[float]) -> float:
        return self._ff * math.tanh(x[F2] / self._ff_v)

    def step(self, theta_m_ref: float) -> None:
        """Advance one tick with the set point ``theta_m_ref`` [rad] held."""
        limit, coulomb, k_l = self._limit_v, self._coulomb, self._k_l
        x = self._floats()
        feedforward = self._feedforward(x)
        u = self._pid(x, theta_m_ref) + feedforward
        saturated = self.saturated = abs(u) > limit
        u_applied = math.copysign(limit, u) if saturated else u
        drive_torque = k_l * u_applied - self._coupling(x)
        omega_m = x[OMEGA_M]
        stuck = omega_m == 0.0 and abs(drive_torque) <= coulomb
        if stuck:
            torque = 0.0
        else:
            direction = omega_m if omega_m != 0.0 else drive_torque
            torque = -math.copysign(coulomb, direction)
        if not saturated:
            torque += k_l * feedforward  # a constant torque over the tick, like friction
        w = self._w
        self._w_x[...] = self._x
        w[N_STATES] = theta_m_ref  # item by item: less overhead than a slice from a tuple
        w[N_STATES + 1] = u_applied
        w[N_STATES + 2] = torque
        new = self._modes[saturated, stuck].dot(w)  # np.dot's BLAS call, less call overhead
        omega_new = float(new[OMEGA_M])
        if omega_m != 0.0 and omega_new * omega_m < 0.0:
            new[OMEGA_M] = omega_new = 0.0
        self._x, self._x_floats = new, None
        self.stuck = omega_new == 0.0


def _systems(p: PlantParams, g: DriveGains) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Continuous (A, B) of each mode; inputs: [set point, saturated voltage, held torque]."""
    j, nu, _, k_l = p.reflected
    k, c, it, mu = p.stiffness_nm_per_rad, p.link_damping, p.link_inertia, p.mu_s
    a = np.zeros((N_STATES, N_STATES))
    b = np.zeros((N_STATES, 3))
    a[THETA_M, OMEGA_M] = a[THETA_T, OMEGA_T] = a[F1, F2] = 1.0
    a[OMEGA_M, [THETA_M, OMEGA_M, THETA_T, OMEGA_T]] = [-k / j, -(nu + c) / j, k / j, c / j]
    a[OMEGA_T, [THETA_M, OMEGA_M, THETA_T, OMEGA_T]] = [k / it, c / it, -k / it, -c / it]
    a[F2, [F1, F2]] = [-1 / mu**2, -2 / mu]
    b[F2, 0] = 1 / mu**2
    b[OMEGA_M, 2] = 1 / j
    saturated = (a.copy(), b.copy())
    saturated[1][OMEGA_M, 1] = k_l / j
    closed = (a.copy(), b.copy())
    ac, bc = closed
    # r_f = c0 f1 + c1 f2 + d r enters u through Kp·b and the integrator xi' = r_f − theta_m
    gain_rf = k_l * g.kp * g.b / j
    ac[OMEGA_M, THETA_M] -= k_l * g.kp / j
    ac[OMEGA_M, OMEGA_M] -= k_l * g.kv / j
    ac[OMEGA_M, XI] += k_l * g.ki / j
    ac[OMEGA_M, [F1, F2]] += [gain_rf * g.c0, gain_rf * g.c1]
    bc[OMEGA_M, 0] += gain_rf * g.d
    ac[XI, [THETA_M, F1, F2]] = [-1.0, g.c0, g.c1]
    bc[XI, 0] = g.d
    systems = {"closed": closed, "saturated": saturated}
    for name, (am, bm) in list(systems.items()):
        a_stuck, b_stuck = am.copy(), bm.copy()
        a_stuck[[THETA_M, OMEGA_M]] = 0.0
        b_stuck[[THETA_M, OMEGA_M]] = 0.0
        systems[name + "_stuck"] = (a_stuck, b_stuck)
    return systems


def zoh_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[[A, B], [0, 0]]: the system with its held inputs w as states, whose exponential over Ts
    is [[Phi, Gamma], [0, I]]."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    return aug


def _discretise(a: np.ndarray, b: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation: x[k+1] = Phi·x[k] + Gamma·w[k]."""
    n = b.shape[0]
    e = expm(zoh_matrix(a, b) * ts)
    return e[:n, :n], e[:n, n:]
