"""Adaptive supervisor in closed loop with the real plant (MATH.md §3–§9; controller/supervisor/).

Truths: ω = PlantParams.omega (clamped-base sqrt(k/(m l²)), the payload in effect); τ = the round
trip (1 + d)·Ts of the delay line including the transport tick, which is what the ZOH-corrected
fit estimates (see tests/controller/sil.py). Lock times are from the motor motion onset found by
the supervisor (|θm − rest mean| > max(3.5 LSB, 6 × rest jitter rms)), which is itself checked to
lie within 0.15 s of the arrival of the move's first set point at the drive. Run with -s to see
the figures of every move.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.controller.sil import (
    CONTINUOUS,
    DELAY_BEFORE_MOVE,
    DELAY_MID_REST,
    NOMINAL,
    PAYLOAD,
    TS,
    Run,
    cached_run,
    describe,
    load_cfg,
    move_metrics,
    ptp,
    scenario,
    simulate,
    variant,
)

pytestmark = pytest.mark.slow


def show(name: str, run: Run) -> None:
    print(f"\n--- {name}\n{describe(run)}")


def assert_locks(run: Run, index: int, omega_s: float, omega_tol: float, tau_s: float,
                 tau_tol: float, earliest_onset_s: float = 0.0,
                 latest_onset_s: float = 0.15) -> None:
    """Move ``index`` locked ω and τ within the given times after onset [s] and tolerances; its
    onset came ``earliest_onset_s`` [s] before its first set point reached the drive at the
    earliest, ``latest_onset_s`` after at the latest."""
    m = move_metrics(run)[index]
    assert earliest_onset_s <= m.onset_s - m.arrival_s <= latest_onset_s, m
    assert m.first_lock_tick is not None and m.first_lock_tick * TS >= m.start_s + m.arrival_s
    assert m.omega_lock_s <= omega_s and abs(m.omega_error) <= omega_tol, m
    assert m.tau_lock_s <= tau_s and abs(m.tau_error) <= tau_tol, m


def assert_settles(run: Run, moves: range, tau_s: float) -> None:
    """Each listed move: overshoot ≤ 5 %, ±5 % settling within 1.2 s + τ of its start."""
    metrics = move_metrics(run)
    for i in moves:
        assert metrics[i].overshoot <= 0.05, metrics[i]
        assert metrics[i].settling_s <= 1.2 + tau_s, metrics[i]


def assert_quiet_end(run: Run) -> None:
    """No growing oscillation over the final rest: the tip's peak-to-peak over its last 3 s is
    below 1e-2 rad and not above 1.5 × that of 3–6 s after the last move (+ 1 mrad). At rest the
    tip jitters by 2–8 mrad with friction (0.5–3 mrad without): gauge noise through D^α."""
    end, last_move = run.t[-1], run.scenario.moves[-1].at_s
    final = ptp(run, end - 3.0, end)
    assert final <= 1e-2 and final <= 1.5 * ptp(run, last_move + 3.0, last_move + 6.0) + 1e-3


# ------------------------------------------------------------------------------ at rest


def test_nothing_locks_or_restarts_at_rest() -> None:
    run = simulate(load_cfg(), variant(NOMINAL, moves=0, t_end_s=8.0))
    assert run.core.lock_events == [] and run.core.restart_events == []
    assert not run.identifying.any()
    # the gauge noise through D^α makes the tip jitter (measured ≈ 2.4 mrad peak), nothing more
    assert np.max(np.abs(run.tip)) < 5e-3


def test_a_move_too_small_to_move_the_motor_times_out() -> None:
    cfg = load_cfg()
    run = simulate(cfg, scenario(((1.0, 2e-4),), 7.0))
    tel = run.core.telemetry()
    assert tel["restarts"] == 1 and tel["locks"] == 0 and tel["timeouts"] == 1
    wait_s = cfg["estimator"]["tau_max_s"] + cfg["supervisor"]["lock_timeout_s"]
    assert np.flatnonzero(run.identifying)[-1] * TS <= 1.0 + wait_s  # from onset, else start
    assert tel["tau_hat"] == cfg["smith"]["tau0_s"] and not tel["identifying"]


# ------------------------------------------------------------------------------ nominal plant


def test_every_maneuver_restarts_and_locks_omega_and_tau() -> None:
    run = cached_run(NOMINAL)
    show("nominal", run)
    assert [e["reason"] for e in run.core.restart_events] == ["maneuver"] * len(NOMINAL.moves)
    for i in range(len(NOMINAL.moves)):
        assert_locks(run, i, omega_s=0.7, omega_tol=2e-3, tau_s=0.5, tau_tol=1e-2)
    assert run.core.supervisor.timeouts == 0


def test_moves_after_the_first_lock_meet_overshoot_and_settling() -> None:
    run = cached_run(NOMINAL)
    assert_settles(run, range(1, len(NOMINAL.moves)), tau_s=0.462)
    assert_quiet_end(run)


def test_identification_runs_from_the_maneuver_start_to_the_second_lock() -> None:
    run = cached_run(NOMINAL)
    ident = np.flatnonzero(run.identifying)
    deadband_ticks = 2  # r moves by < reference_deadband_rad over the quintic's first 2 ticks
    assert 0 <= ident[0] - run.tick(NOMINAL.moves[0].at_s) <= deadband_ticks
    ends = list(ident[np.flatnonzero(np.diff(ident) > 1)]) + [ident[-1]]  # per maneuver
    starts = [e["tick"] for e in run.core.restart_events] + [len(run.t)]
    second_locks = [max(e["tick"] for e in run.core.lock_events if k0 <= e["tick"] < k1)
                    for k0, k1 in zip(starts[:-1], starts[1:], strict=True)]
    assert [k + 1 for k in ends] == second_locks  # both estimators stopped at the second lock


def test_prediction_error_detector_stays_quiet_with_a_right_model() -> None:
    run = cached_run(NOMINAL)
    threshold = run.cfg["supervisor"]["error_threshold_rad"]
    assert run.armed.any()
    assert run.pe_rms[run.armed].max() < 0.5 * threshold


# ------------------------------------------------------------------------------ plant changes


def test_payload_change_between_moves_relocks_and_settles() -> None:
    run = cached_run(PAYLOAD)
    show("payload 50 -> 80 g at 20 s", run)
    assert_locks(run, 2, omega_s=1.0, omega_tol=5e-3, tau_s=1.0, tau_tol=1e-2)
    assert run.core.telemetry()["omega_hat"] == pytest.approx(run.omega_true[-1], rel=5e-3)
    assert_settles(run, range(3, len(PAYLOAD.moves)), tau_s=0.462)
    assert_quiet_end(run)


DELAY_SEEDS = range(1, 7)


def rest_relock(run: Run, error_tick: int) -> tuple[list[dict], list[dict]]:
    """τ locks and provisional τ* between the error trigger and the next move."""
    def at_rest(e: dict) -> bool:
        return error_tick < e["tick"] < run.tick(DELAY_MID_REST.moves[2].at_s)

    locks = [e for e in run.core.lock_events if e["kind"] == "tau" and at_rest(e)]
    return locks, [e for e in run.core.supervisor.provisional_events if at_rest(e)]


@pytest.mark.parametrize("seed", DELAY_SEEDS)
def test_delay_jump_at_rest_is_caught_by_the_prediction_error_then_relocked(seed: int) -> None:
    """A +0.1 s jump at rest: detected by the prediction error at rest, τ relocked at the next
    move at the latest and every later move settled, for each gauge-noise seed. At rest, the
    stored-sample fit gives a τ lock, or a provisional τ* (Kd × 0.5, not a lock), or neither:
    the motor's stick-slip at rest decides (test_delay_jump_at_rest_is_mostly_found_at_rest);
    whatever it gives is right, or a provisional τ* is replaced by a right τ lock at rest within
    1 s. Relocked: τ locks again after the error, at rest or in the next move at the latest,
    and every τ lock from then on has the new round trip."""
    run = cached_run(variant(DELAY_MID_REST, gauge__seed=seed))
    show(f"delay 0.46 -> 0.56 s at 20 s (mid-rest), gauge seed {seed}", run)
    errors = [e for e in run.core.restart_events if e["reason"] == "error"]
    next_move, after_it = (move.at_s for move in DELAY_MID_REST.moves[2:4])
    assert len(errors) == 1 and 20.0 < errors[0]["tick"] * TS < next_move, "not at rest"
    relocks = [e for e in run.core.lock_events
               if e["kind"] == "tau" and e["tick"] > errors[0]["tick"]]
    assert relocks, "τ never locked again after the jump"
    assert relocks[0]["tick"] < run.tick(after_it), "not by the next move"
    assert [lk["value"] for lk in relocks] == pytest.approx([0.562] * len(relocks), rel=1e-2)
    locks, prov = rest_relock(run, errors[0]["tick"])  # the at-rest ones among them, if any
    if prov:
        assert len(prov) == 1 and prov[0]["applied"]
        assert 0.0 < (prov[0]["tick"] - errors[0]["tick"]) * TS <= 1.5
        replaced = any(0 < (lk["tick"] - prov[0]["tick"]) * TS <= 1.0 for lk in locks)
        assert prov[0]["tau"] == pytest.approx(0.562, rel=3e-2) or replaced
    if locks or prov:  # the link is damped before the next move (58 % with the stale τ*)
        assert move_metrics(run)[2].overshoot <= 0.25
    # the move after the jump starts with the hand-over from safe mode to the pre-lock tuning
    # (docs/prelock.md), whose transfer can hold θm back at first: onset 0.16 s after arrival
    assert_locks(run, 2, omega_s=1.0, omega_tol=5e-3, tau_s=1.0, tau_tol=1e-2,
                 latest_onset_s=0.2)
    assert run.core.telemetry()["tau_hat"] == pytest.approx(0.562, rel=1e-2)
    assert not run.core.supervisor.safe
    assert_settles(run, range(3, len(DELAY_MID_REST.moves)), tau_s=0.562)
    assert_quiet_end(run)


def test_delay_jump_at_rest_is_mostly_found_at_rest() -> None:
    """Over the seeds above, a τ lock or a provisional τ* comes at rest in at least four of six
    (six of six measured, seed 3 a provisional τ* then a lock; an earlier build found neither
    with seed 1, whose next move then overshot 58 %)."""
    found = []
    for seed in DELAY_SEEDS:
        run = cached_run(variant(DELAY_MID_REST, gauge__seed=seed))
        error = next(e for e in run.core.restart_events if e["reason"] == "error")
        found.append(any(rest_relock(run, error["tick"])))
    assert sum(found) >= 4, found


def test_delay_jump_just_before_a_move_is_relocked_by_the_maneuver_restart() -> None:
    """As on the bus, the commands queued before the jump keep their delay, so the drive holds
    its set point for the 0.1 s the jump adds, 0.26 s before the move's first set point arrives:
    the motor settling on the held set point can be the onset (measured 0.25 s early); the
    identification started there still locks within the bounds."""
    run = cached_run(DELAY_BEFORE_MOVE)
    show("delay 0.46 -> 0.56 s at 24.8 s", run)
    assert all(e["reason"] == "maneuver" for e in run.core.restart_events)
    assert_locks(run, 2, omega_s=1.0, omega_tol=5e-3, tau_s=1.0, tau_tol=1e-2,
                 earliest_onset_s=-0.3)
    assert_settles(run, range(3, len(DELAY_BEFORE_MOVE.moves)), tau_s=0.562)
    assert_quiet_end(run)


def test_payload_change_without_rest_is_caught_by_the_prediction_error() -> None:
    run = cached_run(CONTINUOUS)
    show("payload 50 -> 80 g at 18.5 s, moves 2 s apart", run)
    reasons = [e["reason"] for e in run.core.restart_events]
    assert reasons == ["maneuver", "maneuver", "error"]
    k_err = run.core.restart_events[-1]["tick"]
    after = {e["kind"]: e for e in reversed(run.core.lock_events) if e["tick"] > k_err}
    lock = after["omega"]
    assert (lock["tick"] - k_err) * TS <= 1.0
    assert lock["value"] == pytest.approx(run.omega_true[-1], rel=5e-3)
    # τ is re-identified at once from the stored samples (in motion: a full lock, unchanged)
    assert (after["tau"]["tick"] - k_err) * TS <= 1.0
    assert after["tau"]["value"] == pytest.approx(run.round_trip_s[-1], rel=1e-2)
    assert not run.core.supervisor.safe  # triggered in motion: full Kd kept
    late = move_metrics(run)[6:]
    assert all(m.overshoot <= 0.05 and m.settling_s <= 1.2 + 0.462 for m in late), late


# ------------------------------------------------------------------------------ variants


def test_without_adaptation_nothing_is_retuned() -> None:
    run = cached_run(variant(NOMINAL, smith__adaptive=False))
    show("smith.adaptive = false (tau0 = 0.5 s against 0.462 s)", run)
    cfg = run.cfg["smith"]
    tel = run.core.telemetry()
    assert (tel["omega_hat"], tel["tau_hat"]) == (cfg["omega0_rad_s"], cfg["tau0_s"])
    assert run.core.lock_events and not any(e["applied"] for e in run.core.lock_events)
    first = move_metrics(run)[0]
    assert abs(first.omega_error) <= 2e-3 and abs(first.tau_error) <= 1e-2  # still identified
    print(f"tip peak-to-peak: {ptp(run, 1.0, 13.0):.3f} rad over the first move, "
          f"{ptp(run, 49.0, 61.0):.3f} rad over the last")


def test_paper_tuning_with_the_plain_predictor_locks_but_rings() -> None:
    """The identification does not depend on the tuning: every move locks as with the default
    one. But the paper's ωc = 12.26 rad/s sits 6 % above ŵ: ζ ≈ 0.06 (MATH.md §6), so even with
    the model locked each move overshoots by about half its amplitude and rings for 6–7 s, where
    ωc = 1.7ŵ gives ≤ 0.5 % and 1.2 s + τ. Measured after the first lock: 48.1–50.3 % and
    6.5–7.0 s (below the 72–81 % of MATH.md §8's reference simulation, and not for the friction:
    48 % without it). The bounds keep 13 points of margin on the overshoot, 2 s on the settling.
    """
    run = cached_run(variant(NOMINAL, tuning__rule="paper", smith__predictor="plain",
                             tuning__prelock__enabled=False))
    show("paper tuning (omega_c = 12.26), plain Smith predictor", run)
    for i in range(len(NOMINAL.moves)):
        assert_locks(run, i, omega_s=0.7, omega_tol=2e-3, tau_s=0.5, tau_tol=1e-2)
    for m in move_metrics(run)[1:]:
        assert 0.35 <= m.overshoot <= 0.65, m  # lightly damped, not unstable
        assert m.settling_s >= 4.5, m


def test_an_open_loop_disarms_the_error_detector_for_the_holdoff() -> None:
    """Sensors missing or the drive holding the arm (its watchdog): the prediction error after
    it is not a plant change; the detector is disarmed until error_holdoff_s after it."""
    from controller.core import ControllerCore
    from tests.controller.sil import load_cfg

    cfg = load_cfg()
    core = ControllerCore.from_config(cfg)
    sup = core.supervisor
    holdoff = round(cfg["supervisor"]["error_holdoff_s"] / TS)
    for _ in range(holdoff + 1):
        core.step(0.0, 0.0, 0.05)
    assert sup.error_armed
    core.coast(3)
    assert not sup.error_armed, "coasting over missing sensors opens the loop"
    for _ in range(holdoff - 1):
        core.step(0.0, 0.0, 0.05)
    assert not sup.error_armed
    core.step(0.0, 0.0, 0.05)
    assert sup.error_armed
    sup.open_loop()
    assert not sup.error_armed
