"""Corrected Padé estimator 1 (MATH.md §3; controller/estimator_delay/pade.py)."""



from controller.estimator_delay import PadeDelayEstimator
from controller.sentinel import Sentinel
from tests.controller.estimator_delay.traces import GATE, TRUTHS, TS, load, replay


def test_pade_is_exact_on_the_pade_plant() -> None:
    truth = TRUTHS["nominal-pade-plant"]
    t, ref, tm = load("nominal-pade-plant")
    est = PadeDelayEstimator(TS, 1e13, GATE)
    fits, lock = replay(est, t, ref, tm, fit_every=1, sentinel=Sentinel(0.2, 0.2, 1e-3, 2))
    late = [e for tt, e in fits if tt >= 0.4]  # from 0.2 s after the command
    assert late and all(e.valid for e in late)
    assert max(abs(e.tau / truth["tau"] - 1) for e in late) < 0.01
    assert max(abs(e.mu / truth["mu"] - 1) for e in late) < 0.01
    assert lock is not None


def test_pade_is_biased_on_a_true_dead_time() -> None:
    t, ref, tm = load("nominal-noisefree")
    fits, _ = replay(PadeDelayEstimator(TS, 1e13, GATE), t, ref, tm, fit_every=10)
    taus = [e.tau for tt, e in fits if tt >= 0.8 and e.valid]
    assert max(abs(x / 0.46 - 1) for x in taus) > 0.05  # MATH §3: never stays within 1 %

