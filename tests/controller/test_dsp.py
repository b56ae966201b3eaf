"""controller.dsp against scipy itself: the same bits from the filters, the SOS design and the
root finder, on the controller's own cases and on random ones."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import linalg, optimize, signal

from controller import dsp
from controller.fractional import oustaloup_zpk
from controller.model import model_matrix
from emulator.plant import PlantParams, _systems, drive_gains, zoh_matrix
from protocol.scipy_c import expm
from rig import config

RNG_SEEDS = range(40)


def _same(a, b) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    assert np.array_equal(a.view(np.uint8), b.view(np.uint8)), np.max(np.abs(a - b))


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_lfilter_and_sosfilt_give_scipy_s_bits(seed):
    rng = np.random.default_rng(seed)
    order = int(rng.integers(1, 5))
    b = rng.normal(size=order + 1)
    a = np.concatenate(([1.0], 0.3 * rng.normal(size=order)))
    x = rng.normal(size=int(rng.integers(1, 400)))
    _same(dsp.lfilter(b, a, x), signal.lfilter(b, a, x))
    zi = rng.normal(size=order)
    for mine, theirs in zip(dsp.lfilter(b, a, x, zi=zi), signal.lfilter(b, a, x, zi=zi),
                            strict=True):
        _same(mine, theirs)
    sos = signal.zpk2sos(rng.uniform(-0.9, 0.9, 4), rng.uniform(-0.9, 0.9, 4), 1.5)
    zi2 = rng.normal(size=(2, 2))
    for mine, theirs in zip(dsp.sosfilt(sos, x, zi2), signal.sosfilt(sos, x, zi=zi2),
                            strict=True):
        _same(mine, theirs)


def test_sosfilt_leaves_its_input_state_alone():
    zi = np.ones((1, 2))
    dsp.sosfilt(np.array([[1.0, 0.5, 0.0, 1.0, -0.5, 0.0]]), np.ones(5), zi)
    assert np.array_equal(zi, np.ones((1, 2)))


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_zpk2sos_pairs_real_roots_as_scipy_does(seed):
    rng = np.random.default_rng(seed)
    nz, np_ = int(rng.integers(0, 9)), int(rng.integers(1, 9))
    z, p = rng.uniform(-1.5, 1.5, nz), rng.uniform(-0.99, 0.99, np_)
    k = float(rng.uniform(0.1, 10))
    _same(dsp.zpk2sos(z, p, k), signal.zpk2sos(z, p, k, pairing="nearest"))


@pytest.mark.parametrize("alpha", [0.3, 0.6, 0.85, 1.0, 1.4, 1.9])
@pytest.mark.parametrize("order", [1, 2, 4])
def test_zpk2sos_of_the_tustin_oustaloup_filters(alpha, order):
    zc, pc, kc = oustaloup_zpk(alpha - 1, 0.1, 1000.0, order)
    c = 2.0 / 0.002
    zd, pd = (c + zc) / (c - zc), (c + pc) / (c - pc)
    _same(dsp.zpk2sos(zd, pd, kc), signal.zpk2sos(zd, pd, kc, pairing="nearest"))


def test_zpk2sos_refuses_complex_roots():
    with pytest.raises(ValueError, match="complex"):
        dsp.zpk2sos([0.5 + 0.1j, 0.5 - 0.1j], [0.2, 0.3], 1.0)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_brentq_takes_scipy_s_steps(seed):
    rng = np.random.default_rng(seed)
    c3, c1, c0 = rng.uniform(0.1, 3), rng.uniform(-2, 2), rng.uniform(-5, 5)

    def f(x: float) -> float:
        return c3 * x**3 + c1 * x + c0 + 0.2 * math.sin(3 * x)

    lo, hi = -10.0, 10.0
    for tol in (1e-12, 1e-6):
        mine = dsp.brentq(f, lo, hi, xtol=tol, rtol=tol)
        theirs = optimize.brentq(f, lo, hi, xtol=tol, rtol=tol)
        assert mine.hex() == float(theirs).hex()


def test_brentq_refuses_an_unbracketed_root_and_nan():
    with pytest.raises(ValueError, match="different signs"):
        dsp.brentq(lambda x: x * x + 1, -1.0, 1.0, xtol=1e-12, rtol=1e-12)
    with pytest.raises(ValueError, match="nan"):
        dsp.brentq(lambda x: math.nan if x > 0.5 else x, -1.0, 1.0, xtol=1e-12, rtol=1e-12)


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("shape", ["full", "upper", "lower", "diagonal", "sparse"])
def test_expm_gives_scipy_s_bits(seed, shape):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    a = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 2)  # scaling and squaring from 0 to ~9
    a = {"full": a, "upper": np.triu(a), "lower": np.tril(a), "diagonal": np.diag(np.diag(a)),
         "sparse": a * (rng.uniform(size=(n, n)) < 0.3)}[shape]
    _same(expm(a), linalg.expm(a))


@pytest.mark.parametrize("payload_kg", [0.001, 0.05, 0.3])
def test_expm_of_the_plant_and_the_predictor_model_gives_scipy_s_bits(payload_kg):
    params = PlantParams.from_config(config.load(overrides=[f"plant.payload_kg={payload_kg}"]))
    for a, b in _systems(params, drive_gains(params)).values():
        _same(expm(zoh_matrix(a, b) * 0.002), linalg.expm(zoh_matrix(a, b) * 0.002))
    for omega, mu in ((11.5, 0.05), (4.0, 0.02), (30.0, 0.2)):
        _same(expm(model_matrix(omega, mu) * 0.002), linalg.expm(model_matrix(omega, mu) * 0.002))


def test_expm_refuses_what_is_no_square_matrix():
    for bad in (np.ones(3), np.ones((2, 3)), np.ones((1, 1))):
        with pytest.raises(ValueError, match="square"):
            expm(bad)


def test_the_controller_and_the_plant_import_neither_scipy_signal_optimize_nor_linalg():
    code = ("import sys, controller.node, controller.fitting, emulator.plant, rig.runs.sil; "
            "print(sorted(m for m in ('scipy.signal', 'scipy.optimize', 'scipy.linalg', "
            "'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
