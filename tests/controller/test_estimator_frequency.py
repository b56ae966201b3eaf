"""Estimator 2 (MATH.md §4): exact ODE data, restart, printed filter (19), traces. What an update
costs is benchmarks/estimator_costs.py's (a wall-clock figure, not a test's)."""

import csv
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller.estimator_frequency import FrequencyEstimator
from controller.operators import Chain
from controller.sentinel import Sentinel
from tests.conftest import DATA

K = 1.66
W = math.sqrt(K / (0.05 * 0.5**2))  # 11.524 rad/s
CHI = 0.37  # gauge offset [N·m]
COND_MAX = 1e13


def theta_m(t):
    """Smooth analytic motor motion [rad] with an offset, a drift and resonance content."""
    return 0.2 + 0.1 * t + 0.3 * np.sin(2.1 * t) + 0.05 * np.sin(15.0 * t + 0.4)


def exact_data(ts: float, t_end: float = 3.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, θm, Γ̂) with θt from the exact ODE m l² θ̈t = k(θm − θt), nonzero initial deflection."""
    t = np.arange(round(t_end / ts) + 1) * ts

    def rhs(tt, x):
        return [x[1], W * W * (theta_m(tt) - x[0])]

    x0 = [float(theta_m(0.0)) + 0.04, 0.3]
    sol = solve_ivp(rhs, (0.0, t[-1]), x0, t_eval=t, method="DOP853", rtol=1e-11, atol=1e-13)
    th = theta_m(t)
    return t, th, K * (th - sol.y[0]) + CHI


def run(est, th, ga, i0: int, n: int):
    out = None
    for i in range(i0, i0 + n):
        out = est.update(float(th[i]), float(ga[i]))
    return out


@pytest.mark.parametrize(("ts", "tol"), [(0.001, 1e-4), (0.002, 5e-4)])
def test_recovers_omega_and_k_on_exact_data_started_mid_motion(ts: float, tol: float) -> None:
    t, th, ga = exact_data(ts)
    est = FrequencyEstimator(ts, COND_MAX)
    res = run(est, th, ga, round(1.3 / ts), round(1.0 / ts))  # start at 1.3 s, 1 s of data
    assert res.valid
    assert abs(res.omega / W - 1) < tol
    assert abs(res.k / K - 1) < tol


def test_restart_mid_motion_equals_a_fresh_start() -> None:
    ts = 0.002
    _t, th, ga = exact_data(ts)
    a = FrequencyEstimator(ts, COND_MAX)
    run(a, th, ga, 200, 450)  # 0.4 s .. 1.3 s, then restart
    a.reset()
    b = FrequencyEstimator(ts, COND_MAX)
    ra = run(a, th, ga, 650, 400)
    rb = run(b, th, ga, 650, 400)
    assert ra == rb
    assert abs(ra.omega / W - 1) < 1e-3


def test_gauge_sign_and_gain_scale_k_only() -> None:
    ts = 0.002
    _t, th, ga = exact_data(ts)
    ref = run(FrequencyEstimator(ts, COND_MAX), th, ga, 650, 500)
    flipped = run(FrequencyEstimator(ts, COND_MAX), th, -ga, 650, 500)
    scaled = run(FrequencyEstimator(ts, COND_MAX), th, 1.3 * ga, 650, 500)
    assert flipped.omega == pytest.approx(ref.omega, rel=1e-9)
    assert flipped.k == pytest.approx(-ref.k, rel=1e-9)
    assert scaled.omega == pytest.approx(ref.omega, rel=1e-9)
    assert scaled.k == pytest.approx(1.3 * ref.k, rel=1e-9)


def test_invalid_without_motion() -> None:
    est = FrequencyEstimator(0.002, COND_MAX)
    results = [est.update(0.1, 0.05) for _ in range(500)]
    assert not any(r.valid for r in results)


class PrintedFilter19:
    """Estimator 2 with the paper's printed filter (19): β2, γ2 inputs below t³ sign-flipped."""

    def __init__(self, ts: float) -> None:
        self.ts = ts
        self.chains = [Chain(ts) for _ in range(3)]
        self.k = 0
        self.gram = [0.0] * 5

    def update(self, x: float, g: float) -> float:
        if self.k == 0:
            self.x0, self.g0 = x, g
        t = self.k * self.ts
        self.k += 1
        x, g = x - self.x0, g - self.g0
        a = self.chains[0].update(0.0, 0.0, -(t**3) * g, 3 * t * t * g)
        b = self.chains[1].update(t**3 * x, 9 * t * t * x, -18 * t * x, 6 * x)
        c = self.chains[2].update(t**3 * g, 9 * t * t * g, -18 * t * g, 6 * g)
        s = self.gram
        for j, v in enumerate((a * a, a * b, b * b, a * c, b * c)):
            s[j] += v
        det = s[0] * s[2] - s[1] ** 2
        w2 = (s[3] * s[2] - s[1] * s[4]) / det if det > 0 else math.nan
        return math.sqrt(w2) if w2 > 0 else math.nan


def test_printed_filter_19_is_wrong() -> None:
    ts = 0.002
    # a constant maps to 2t³ instead of 0 through the printed β2 chain
    chain = Chain(ts)
    t_end = 1.0
    for k in range(round(t_end / ts) + 1):
        t = k * ts
        r = chain.update(t**3, 9 * t * t, -18 * t, 6.0)
    assert r == pytest.approx(2 * t_end**3, rel=1e-4)
    # ... and ω comes out several % off on exact data where the corrected form is within 5e-4
    _t, th, ga = exact_data(ts)
    printed = PrintedFilter19(ts)
    for i in range(650, 1150):
        w_printed = printed.update(float(th[i]), float(ga[i]))
    correct = run(FrequencyEstimator(ts, COND_MAX), th, ga, 650, 500)
    assert abs(correct.omega / W - 1) < 5e-4
    assert not abs(w_printed / W - 1) < 0.02  # nan (ŵ² < 0) also counts as wrong


def load(name: str) -> tuple[np.ndarray, ...]:
    with open(DATA / f"{name}.csv") as f:
        rows = list(csv.DictReader(f))
    return tuple(np.array([float(r[c]) for r in rows]) for c in ("t", "theta_ref", "theta_m",
                                                                    "gauge"))


@pytest.mark.parametrize("name", ["nominal-noisefree", "nominal-noise1pct"])
def test_reference_trace_started_at_onset(name: str) -> None:
    truth = json.loads((DATA / "truths.json").read_text())[name]
    t, _ref, tm, ga = load(name)
    onset = int(np.flatnonzero(np.abs(tm - tm[0]) > 3.5 * truth["encoder_lsb"])[0])
    assert t[onset] == pytest.approx(truth["onset_s"])
    est = FrequencyEstimator(truth["ts"], COND_MAX)
    sent = Sentinel(0.1, 0.1, 1e-3)
    for i in range(onset, len(t)):
        e = est.update(float(tm[i]), float(ga[i]))
        if sent.update(e.omega, e.valid).converged:
            break
    assert sent.converged
    after_onset = t[i] - t[onset]
    assert 0.45 <= after_onset <= 0.70  # MATH §8: 0.486 s noise-free, 0.55–0.68 s with noise
    assert abs(sent.state.value / truth["omega"] - 1) < 2e-3
    assert abs(e.k / truth["k"] - 1) < 5e-3
