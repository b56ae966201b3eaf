"""The loop at the gauge noise the estimators claim (#13: 0.015 N·m ≈ 5 % of the torque rms), in
SIL with the real plant, drive and supervisor (tests/controller/sil.py).

Without a noise budget on F, the set point jitters by ≈ 0.2 rad rms once τ* = the truth (F's
high-frequency gain b2/Tf² is 5× that at the priors): the drive faults on its following error,
the prediction error (σ/k̂ ≈ 9 mrad of white noise in it, above the 6 mrad threshold) calls a
restart at rest 4 s after the locks, safe mode sets Kd = 0, its τ fit at rest never locks, and
the next move runs with Kd = 0 until ω relocks after its peak: 60 % overshoot.
"""

from __future__ import annotations

import numpy as np

from tests.controller.sil import load_cfg, move_metrics, scenario, simulate

NOISY = scenario(((1.0, 0.5), (8.0, 0.0)), 11.0, gauge__noise_std_nm=0.015)


def test_every_move_meets_10_pct_overshoot_at_5_pct_gauge_noise() -> None:
    run = simulate(load_cfg(), NOISY)
    metrics = move_metrics(run)
    print("\n" + "\n".join(f"overshoot {100 * m.overshoot:.1f} %" for m in metrics))
    assert all(m.overshoot <= 0.10 for m in metrics), metrics  # was 7 % and 61 %
    assert [ev["reason"] for ev in run.core.restart_events] == ["maneuver", "maneuver"]
    rest = slice(run.tick(5.0), run.tick(8.0))  # after the locks, before move 2
    jitter = np.std(np.diff(run.u[rest])) / np.sqrt(2.0)  # white part of θm* [rad]
    assert jitter <= 1.2 * load_cfg()["smith"]["output_noise_max_rad"], jitter
