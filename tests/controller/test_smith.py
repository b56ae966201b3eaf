"""Smith predictor with Kd·D^α feedback, offline closed loop (MATH.md §7, §8)."""

from __future__ import annotations

import cmath
import tomllib

import numpy as np
import pytest
from scipy import signal

from controller.filter_f import filter_f_continuous, filter_f_discrete
from controller.fractional import FractionalSettings
from controller.smith import ModelParams, SmithPredictor, model_zoh
from controller.tuning import gains
from protocol.timing import TS_S as TS
from tests.conftest import REPO

CFG = tomllib.loads((REPO / "hil.toml").read_text())
W, TAU, MU, K = 11.524, 0.46, 0.03, 1.66  # MATH.md §1 nominal plant
TF = CFG["smith"]["filter_tf_s"]
DEFAULTS = FractionalSettings.from_config(CFG)
# band edge 1000 rad/s (hil.toml): needed for ≤ 5 % overshoot at ωc = 1.7w (300 rad/s: 6.2 %)
WIDE = FractionalSettings(DEFAULTS.band_low_rad_s, 1000.0, DEFAULTS.order, 1000.0)


class Plant:
    """θt = G_θ·M·e^(−τs)·θm*, exact ZOH; outputs encoder θm and gauge Γ̂ = k(θm − θt) + χ."""

    def __init__(self, chi: float = 0.0, tip0: float = 0.0) -> None:
        w2 = W * W
        a = np.array([[0, 1, 0, 0], [-1 / MU**2, -2 / MU, 0, 0], [0, 0, 0, 1], [w2, 0, -w2, 0]])
        b = np.array([[0], [1 / MU**2], [0], [0]])
        ad, bd, *_ = signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), TS, method="zoh")
        self.ad, self.bd = ad, bd[:, 0]
        self.x = np.array([0.0, 0.0, tip0, 0.0])
        self.queue = [0.0] * round(TAU / TS)
        self.chi = chi

    def sensors(self) -> tuple[float, float, float]:
        """(θm [rad], Γ̂ [N·m], θt [rad]) at this sample."""
        return self.x[0], K * (self.x[0] - self.x[2]) + self.chi, self.x[2]

    def apply(self, u: float) -> None:
        self.queue.append(u)
        self.x = self.ad @ self.x + self.bd * self.queue.pop(0)


def controller(predictor: str = "filtered", fractional: FractionalSettings = DEFAULTS,
               omega: float = W, tau: float = TAU) -> SmithPredictor:
    """Perfect-model controller (unless omega/tau given) tuned with ωc = 1.7·w*."""
    alpha, kd = gains(80.0, 1.7 * omega, omega)
    return SmithPredictor(TS, predictor, ModelParams(omega, tau, MU, K, kd, alpha, TF), fractional,
                          1.5)


def simulate(sp: SmithPredictor, plant: Plant, r: float, t_end: float,
             hook=None, lost=frozenset()) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop for t_end s; returns (θt, u). hook(k, sp) runs before each step; the ticks in
    ``lost`` have no sensors (the predictor coasts)."""
    n = round(t_end / TS)
    tip, u = np.empty(n), np.empty(n)
    for k in range(n):
        if hook is not None:
            hook(k, sp)
        tm, g, tip[k] = plant.sensors()
        u[k] = sp.coast() if k in lost else sp.step(r, tm, g)
        plant.apply(u[k])
    return tip, u


def step_metrics(tip: np.ndarray, r: float) -> tuple[float, float]:
    """(overshoot [fraction], ±5 % settling time [s])."""
    outside = np.nonzero(np.abs(tip - r) > 0.05 * abs(r))[0]
    return (tip.max() - r) / r, (outside[-1] + 1) * TS


def test_model_is_the_exact_zoh_discretisation() -> None:
    mine = model_zoh(W, MU, TS)
    ref = Plant()
    rows = [(0, (0, 1)), (1, (0, 1)), (2, (0, 1, 2, 3)), (3, (0, 1, 2, 3))]
    expect = []
    for i, cols in rows:
        expect += [ref.ad[i, j] for j in cols] + [ref.bd[i]]
    assert np.allclose(mine, expect, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize(("order", "rolloff"), [(2, 0.0), (2, 100.0), (3, 0.0), (3, 100.0)])
def test_filter_f_has_unit_dc_gain_and_cancels_the_delay_at_w(order: int, rolloff: float) -> None:
    b2, b1 = filter_f_continuous(W, TAU, TF, order, rolloff)
    jw = 1j * W
    pole = jw / rolloff + 1 if rolloff else 1.0
    f = (b2 * jw**2 + b1 * jw + 1) / ((TF * jw + 1) ** order * pole)
    assert f == pytest.approx(cmath.exp(jw * TAU))
    b, a = filter_f_discrete(W, TAU, TF, TS, order, rolloff)
    n = order + (1 if rolloff else 0)
    assert len(b) == len(a) == n + 1
    z = cmath.exp(1j * W * TS)
    fz = np.polyval(b[::-1], 1 / z) / np.polyval(a[::-1], 1 / z)
    tol = 10.0 ** (2 * n - 16)  # the coefficients of order n reach kk^n ≈ 1e3n
    assert fz == pytest.approx(cmath.exp(jw * TAU), abs=tol)
    assert b.sum() / a.sum() == pytest.approx(1.0, abs=tol)
    if n > 2:  # strictly proper: no gain at Nyquist (z = −1)
        assert abs(np.polyval(b[::-1], -1.0)) < 1e-12


@pytest.mark.parametrize("predictor", ["filtered", "plain"])
def test_tip_step_overshoot_and_settling(predictor: str) -> None:
    tip, _ = simulate(controller(predictor, WIDE), Plant(), 0.5, 4.0)
    overshoot, settling = step_metrics(tip, 0.5)
    assert overshoot <= 0.05
    assert settling <= 1.2 + TAU


def test_tip_step_with_math_md_300_rad_s_band_limits() -> None:
    narrow = FractionalSettings(DEFAULTS.band_low_rad_s, 300.0, DEFAULTS.order, 300.0)
    tip, _ = simulate(controller("filtered", narrow), Plant(), 0.5, 4.0)
    overshoot, settling = step_metrics(tip, 0.5)
    assert overshoot <= 0.07  # measured 6.2 %: the 300 rad/s band edge lags 3.7° at ωc
    assert settling <= 1.2 + TAU


def test_set_point_response_does_not_depend_on_the_filter() -> None:
    tip_f, _ = simulate(controller("filtered"), Plant(), 0.5, 3.0)
    tip_p, _ = simulate(controller("plain"), Plant(), 0.5, 3.0)
    assert np.max(np.abs(tip_f - tip_p)) < 1e-6


def test_gauge_offset_is_rejected() -> None:
    tip0, _ = simulate(controller(), Plant(chi=0.0), 0.5, 10.0)
    tip5, _ = simulate(controller(), Plant(chi=0.5), 0.5, 10.0)
    assert abs(tip5[-1] - tip0[-1]) <= 1e-4
    assert abs(tip0[-1] - 0.5) < 5e-3  # only the slow fractional creep remains


def test_prediction_error_is_the_offset_with_a_perfect_model() -> None:
    errs: list[float] = []
    simulate(controller(), Plant(chi=0.5), 0.5, 3.0,
             hook=lambda k, sp: errs.append(sp.prediction_error))
    assert np.allclose(errs[1:], -0.5 / K, atol=1e-9)  # errs[0]: before the first step
    wrong: list[float] = []
    simulate(controller(omega=0.9 * W), Plant(chi=0.5), 0.5, 3.0,
             hook=lambda k, sp: wrong.append(sp.prediction_error))
    assert np.ptp(wrong[1:]) > 0.01


def test_initial_deflection_persists_with_plain_and_decays_with_filtered() -> None:
    late = slice(round(4.0 / TS), None)
    tip_p, _ = simulate(controller("plain"), Plant(tip0=0.1), 0.0, 6.0)
    tip_f, _ = simulate(controller("filtered"), Plant(tip0=0.1), 0.0, 6.0)
    assert np.ptp(tip_p[late]) / 2.0 > 0.05
    assert np.max(np.abs(tip_f[late])) < 1e-3


def test_retune_at_rest_causes_no_kick() -> None:
    k_retune = round(12.0 / TS)
    alpha, kd = gains(80.0, 1.7 * 11.54, 11.54)

    def hook(k: int, s: SmithPredictor) -> None:
        if k == k_retune:  # new w*, τ*, μ*, Kd and k̂: ŷ and Kd·ŷ jump by ~0.04 and ~0.003
            s.retune(11.54, 0.47, 0.032, kd, alpha, k=1.9)

    sp = controller()
    _, u = simulate(sp, Plant(chi=0.5), 0.5, 13.0, hook)
    assert sp.delay_samples == round(0.47 / TS)
    assert np.max(np.abs(np.diff(u[k_retune - 500:]))) < 1e-6


def test_retune_mid_motion_keeps_this_sample_command() -> None:
    k_retune = round(0.8 / TS)
    alpha, kd = gains(80.0, 1.7 * 10.0, 10.0)

    def hook(k: int, s: SmithPredictor) -> None:
        if k == k_retune:
            s.retune(10.0, 0.4, 0.05, kd, alpha, k=1.5)

    _, u_ref = simulate(controller(), Plant(chi=0.2), 0.5, 1.0)
    _, u_new = simulate(controller(), Plant(chi=0.2), 0.5, 1.0, hook)
    assert u_new[k_retune] == pytest.approx(u_ref[k_retune], abs=1e-12)
    assert u_new[k_retune + 1] != u_ref[k_retune + 1]  # the new parameters act from then on


def test_a_change_of_alpha_and_tf_mid_motion_is_bumpless_with_the_transfer() -> None:
    """Pre-lock → performance tuning mid-move (docs/prelock.md): a new α rebuilds D^α at rest. The
    transfer keeps this sample's θm* and lets the difference decay; without it θm* jumps by the
    old D^α output. What is left is the new D^α's start without memory (a 4 mrad step here)."""
    k_retune = round(0.9 / TS)
    alpha, kd = gains(110.0, 1.5 * W, W)

    def run(transfer_s: float, retune: bool) -> tuple[SmithPredictor, np.ndarray]:
        sp = SmithPredictor(TS, "filtered", ModelParams(W, TAU, MU, K, kd, alpha, 0.4),
                            DEFAULTS, 1.5, transfer_s=transfer_s)

        def hook(k: int, s: SmithPredictor) -> None:
            if retune and k == k_retune:
                s.retune(W, TAU, MU, *gains(80.0, 1.7 * W, W)[::-1], tf=TF)

        return sp, simulate(sp, Plant(chi=0.2), 0.5, 1.2, hook)[1]

    _, u_ref = run(0.2, retune=False)
    _, u_jump = run(0.0, retune=True)
    sp, u_new = run(0.2, retune=True)
    assert (sp.params.alpha, sp.filter_tf_s) == (pytest.approx(80.0 / 90.0), TF)
    jump = abs(u_jump[k_retune] - u_ref[k_retune])
    assert jump > 10.0 * np.max(np.abs(np.diff(u_ref[k_retune - 50:k_retune])))
    assert u_new[k_retune] == pytest.approx(u_ref[k_retune], abs=1e-12)
    assert np.max(np.abs(np.diff(u_new[k_retune:]))) < 0.5 * jump


def test_retune_before_motion_equals_a_controller_built_with_the_new_model() -> None:
    k_retune = round(0.5 / TS)
    alpha, kd = gains(80.0, 1.7 * W, W)

    def hook(k: int, s: SmithPredictor) -> None:
        if k == k_retune:
            s.retune(W, TAU, MU, kd, alpha)

    r_step = round(1.0 / TS)

    def run(sp: SmithPredictor, h) -> np.ndarray:
        plant, tips = Plant(chi=0.3), []
        for k in range(round(3.0 / TS)):
            if h is not None:
                h(k, sp)
            tm, g, tip = plant.sensors()
            tips.append(tip)
            plant.apply(sp.step(0.5 if k >= r_step else 0.0, tm, g))
        return np.array(tips)

    tip_retuned = run(controller(omega=11.54, tau=0.5), hook)
    tip_perfect = run(controller(), None)
    assert np.max(np.abs(tip_retuned - tip_perfect)) < 1e-9


def test_invalid_arguments_name_the_key() -> None:
    with pytest.raises(ValueError, match="predictor"):
        SmithPredictor(TS, "smart", ModelParams(W, TAU, MU, K, 0.1, 0.9, TF), DEFAULTS, 1.5)
    with pytest.raises(ValueError, match="tau_s"):
        controller().retune(W, 2.0, MU, 0.1, 0.9)


def test_from_config_uses_the_nominal_model() -> None:
    sp = SmithPredictor.from_config(CFG, ts_s=TS)
    assert sp.params.omega_rad_s == CFG["smith"]["omega0_rad_s"]
    assert sp.delay_samples == round(CFG["smith"]["tau0_s"] / TS)
    assert sp.predictor == CFG["smith"]["predictor"]


def test_step_computes_on_python_floats_before_and_after_a_retune() -> None:
    """Floats in, floats out: a numpy scalar among the model's coefficients would make every
    per-tick operation of the predictor, D^α and the supervisor several times slower."""
    sp = controller()
    alpha, kd = gains(80.0, 1.7 * 11.0, 11.0)
    outputs = []
    for k in range(20):
        if k == 10:
            sp.retune(11.0, 0.4, 0.04, kd, alpha, k=1.5)
        outputs += [sp.step(0.1, 0.01 * k, 0.05), sp.prediction_error, sp.y_hat]
    assert {type(v) for v in outputs} == {float}


def test_with_a_reference_model_the_set_point_is_followed_as_the_performance_tuning_does() -> None:
    """Pre-lock feedback (φm = 120°) with the performance tuning as the set point's reference
    model (docs/prelock.md): on an exact model ŷ = y_m, so the tip follows a move exactly as under
    the performance tuning alone, across ticks without sensors too (the reference model coasts
    with the predictor's); without the reference model the robust feedback overshoots."""
    perf_alpha, perf_kd = gains(80.0, 1.7 * W, W)
    pre_alpha, pre_kd = gains(120.0, 1.7 * W, W)
    lost = frozenset(range(300, 1200, 37)) | frozenset(range(500, 510))

    def tip(kd: float, alpha: float, reference: tuple[float, float] | None) -> np.ndarray:
        sp = SmithPredictor(TS, "filtered", ModelParams(W, TAU, MU, K, kd, alpha, 0.3, 3,
                                                        reference), DEFAULTS, 1.5)
        return simulate(sp, Plant(chi=0.2), 0.5, 3.0, lost=lost)[0]

    performance = tip(perf_kd, perf_alpha, None)
    followed = tip(pre_kd, pre_alpha, (perf_alpha, perf_kd))
    robust_only = tip(pre_kd, pre_alpha, None)
    assert np.max(np.abs(followed - performance)) < 1e-9
    assert np.max(robust_only) > 1.1 * np.max(performance)  # ≈ 20 % overshoot
