"""Traces for the delay-estimator tests: the reference traces of shared/data, a simulated
θm of M_μ e^(−τs) driven by a quintic command, and a replay of a trace through an estimator.
Units: t [s], angles [rad]."""

import csv
import json
import math

import numpy as np
from scipy.signal import lsim

from tests.conftest import DATA

TRUTHS = json.loads((DATA / "truths.json").read_text())
TS = 0.002
LSB = 7e-5
GATE = 3.5 * LSB  # onset: |θm − θm(0)| above 3.5 encoder LSB
NOISE = LSB / math.sqrt(12.0)


def load(name: str) -> tuple[np.ndarray, ...]:
    with open(DATA / f"{name}.csv") as f:
        rows = list(csv.DictReader(f))
    return tuple(np.array([float(r[c]) for r in rows]) for c in ("t", "theta_ref", "theta_m"))


def quintic(t: np.ndarray, start: float = 0.2, duration: float = 0.4, amp: float = 0.5):
    s = np.clip((t - start) / duration, 0.0, 1.0)
    return amp * (10 * s**3 - 15 * s**4 + 6 * s**5)


def simulate_plant(tau: float, mu: float, hold: str, t_end: float = 2.0):
    """θm of M_μ e^(−τs) driven by the held quintic command, quantised to the encoder LSB."""
    t = np.arange(round(t_end / TS) + 1) * TS
    cmd = quintic(t)
    sub = 50
    tf = np.arange(len(t) * sub) * (TS / sub)
    if hold == "foh":
        u = np.interp(tf - tau, t, cmd, left=0.0)
    else:
        idx = np.clip(np.floor((tf - tau) / TS + 1e-9).astype(int), -1, len(t) - 1)
        u = np.where(idx >= 0, cmd[np.maximum(idx, 0)], 0.0)
    _tt, y, _x = lsim(([1.0], [mu * mu, 2 * mu, 1.0]), u, tf, interp=(hold == "foh"))
    return t, cmd, LSB * np.round(y[::sub] / LSB)


def replay(est, t, ref, tm, fit_every=4, sentinel=None):
    """Run a trace through an estimator; return [(t, estimate)] of the fits and the lock time."""
    fits, lock, last = [], None, None
    for i in range(len(t)):
        est.update(float(ref[i]), float(tm[i]))
        if i % fit_every == 0:
            last = est.fit()
            fits.append((t[i], last))
        if sentinel is not None and last is not None:
            if sentinel.update(last.tau, last.valid).converged:
                lock = t[i]
                break
    return fits, lock


def first_valid(fits):
    return next((tt, e) for tt, e in fits if e.valid)


def respond(cmd: np.ndarray, tau: float, mu: float) -> np.ndarray:
    """θm of M_μ e^(−τs) driven by the FOH-interpolated cmd (at rest at cmd[0] before), on the
    encoder grid."""
    t = np.arange(len(cmd)) * TS
    sub = 20
    tf = np.arange(len(t) * sub) * (TS / sub)
    u = np.interp(tf - tau, t, cmd - cmd[0], left=0.0)
    _tt, y, _x = lsim(([1.0], [mu * mu, 2 * mu, 1.0]), u, tf)
    return LSB * np.round((y[::sub] + cmd[0]) / LSB)

