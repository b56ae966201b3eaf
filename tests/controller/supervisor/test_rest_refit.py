"""The stored-sample τ fit after an error trigger at rest, on a HIL run's own samples.

At rest a delay jump shows only when the loop, now with a stale τ*, rings up from the noise; the
prediction error then triggers, safe mode holds Kd at 0 and the arm's ring decays by its own
structural damping alone (~10 mrad rms for seconds) until a τ comes. On the rig, the motor moves
only ~3 mrad peak to peak over the scored samples (stick-slip, encoder LSB), so a right fit
leaves a relative residual of 0.29–0.33 while the stale model leaves ~1.3; the looser gate
(supervisor.error_fit_max_rel_residual) must let it through, the reference ratio telling it
from the stale model.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.supervisor import SupervisorSettings, TauChannel
from controller.supervisor.history import InputHistory
from protocol.timing import TS_S
from tests.controller.sil import load_cfg

DATA = Path(__file__).parent / "data" / "hil-delay-jump-at-rest.csv"
TRIGGER_TICK = 7879
MODEL_IN_USE = (0.46104, 0.02974)  # (τ*, μ*) [s] locked before the jump
ROUND_TRIP_S = 0.562  # forward 0.56 s + the return's SYNC-to-command tick
WITHIN_S = 1.0
"""A τ (lock or provisional) this soon after the trigger with inline fits: the controller's fit
worker offers fewer (one at a time, a few ticks each), and the arm rings meanwhile."""


def samples() -> list[tuple[int, float, float]]:
    """(supervisor tick, θm* sent [rad], θm [rad]) of the recorded run."""
    lines = [ln for ln in DATA.read_text().splitlines() if not ln.startswith("#")][1:]
    return [(int(a), float(b), float(c)) for a, b, c in (ln.split(",") for ln in lines)]


def refit(settings: SupervisorSettings) -> tuple[str, int, float] | None:
    """Replay the trigger's restart from stored samples and the ticks after it as the supervisor
    does (inline fits): the first τ lock or provisional τ*, (kind, ticks after, τ [s])."""
    rows = samples()
    history = InputHistory.for_fits(settings.identify, settings.oe_history_transient_s)
    for tick, u, theta in rows:
        if tick < TRIGGER_TICK:
            history.push(u, theta)
    tau = TauChannel(settings)
    tau.restart_from_history(*history.samples(), TRIGGER_TICK, MODEL_IN_USE, after_error=True)
    for tick, u, theta in (row for row in rows if row[0] >= TRIGGER_TICK):
        tau.update(u, theta, tick, tick - TRIGGER_TICK, inline_fit=True)
        lock = tau.offer()
        if lock is not None:
            return "lock", tick - TRIGGER_TICK, lock[0]
        found = tau.offer_provisional()
        if found is not None:
            return "provisional", tick - TRIGGER_TICK, found[0]
    return None


def test_a_right_tau_comes_at_rest_from_the_rigs_own_stored_samples() -> None:
    found = refit(SupervisorSettings.from_config(load_cfg(), TS_S))
    assert found is not None, "no τ at rest: the arm rings with Kd = 0 until the next move"
    kind, ticks, value = found
    assert ticks * TS_S <= WITHIN_S, found
    assert value == pytest.approx(ROUND_TRIP_S, rel=2e-2), found


def test_the_former_gate_rejected_those_fits() -> None:
    """With the gate at 0.3 (before), the same samples give a τ only 1.33 s after the trigger
    inline, and none before the next move in the run they come from: the test above is about
    the gate, not a fixture that any setting passes."""
    cfg = load_cfg(supervisor__error_fit_max_rel_residual=0.3)
    found = refit(SupervisorSettings.from_config(cfg, TS_S))
    assert found is None or found[1] * TS_S > WITHIN_S, found
