"""The supervisor's identification channels on the reference trace of shared/data (0.5 rad
quintic, exact dead time τ = 0.46 s, onset at 0.7 s): states, gates, locks and stale fits
(MATH.md §3–§5, §9.5; controller/supervisor/omega.py, tau.py)."""

from __future__ import annotations

import pytest

from controller.supervisor import OmegaChannel, OmegaState, SupervisorSettings, TauChannel, TauState
from tests.controller.estimator_delay.traces import DATA, TRUTHS, TS
from tests.controller.sil import load_cfg

TRUTH = TRUTHS["nominal-noisefree"]


def trace() -> list[tuple[float, float, float, float]]:
    """(t, θm*, θm, Γ̂) per tick."""
    rows = (DATA / "nominal-noisefree.csv").read_text().splitlines()[1:]
    return [tuple(float(x) for x in row.split(",")) for row in rows]


@pytest.fixture(scope="module")
def settings() -> SupervisorSettings:
    return SupervisorSettings.from_config(load_cfg(), TS)


def test_omega_waits_for_the_onset_then_locks(settings: SupervisorSettings) -> None:
    ch = OmegaChannel(settings.identify, settings.policy.min_gauge_excursion_nm)
    assert ch.state is OmegaState.IDLE and not ch.pending
    ch.restart()
    assert ch.state is OmegaState.WAITING and ch.pending and not ch.running
    lock = None
    for t, _ref, tm, ga in trace():
        if t >= TRUTH["onset_s"]:
            ch.onset()
        if ch.running:
            lock = ch.update(tm, ga, TRUTH["gauge_offset"], after_onset=True)
            if lock is not None:
                break
    assert lock is not None and lock[0] == pytest.approx(TRUTH["omega"], rel=2e-3)
    assert lock[1] == pytest.approx(TRUTH["k"], rel=1e-2)
    assert ch.locked and ch.state is OmegaState.IDLE


def test_omega_never_locks_without_gauge_excursion_or_before_onset(
        settings: SupervisorSettings) -> None:
    ch = OmegaChannel(settings.identify, settings.policy.min_gauge_excursion_nm)
    ch.restart(excited=False)
    ch.onset()
    quiet = [ch.update(tm, ga, ga, after_onset=True) for _t, _r, tm, ga in trace()]  # Γ̂ = rest
    ch.restart(excited=True)  # an error trigger: running at once, gate passed
    assert ch.running
    early = [ch.update(tm, ga, TRUTH["gauge_offset"], after_onset=False)
             for _t, _r, tm, ga in trace()]
    assert quiet == early == [None] * len(quiet)


def run_tau(ch: TauChannel, rows: list[tuple[float, float, float, float]],
            inline_fit: bool = True) -> tuple[float, float] | None:
    _t0, ref0, tm0, _g0 = rows[0]
    ch.restart_from_rest(0.03, 3.5 * 7e-5, tm0, (ref0, tm0))
    for k, (_t, ref, tm, _ga) in enumerate(rows[1:], start=1):
        ch.update(ref, tm, k, k, inline_fit)
        lock = ch.offer()
        if lock is not None:
            return lock
    return None


def test_tau_from_rest_locks_the_dead_time(settings: SupervisorSettings) -> None:
    ch = TauChannel(settings)
    lock = run_tau(ch, trace())
    # hil.toml's actuator is a ZOH (Ts/2 subtracted); the trace's input is FOH-interpolated
    assert lock is not None and lock[0] == pytest.approx(TRUTH["tau"] - TS / 2, abs=0.1 * TS)
    assert lock[1] == pytest.approx(TRUTH["mu"], rel=1e-2)
    assert ch.locked and ch.state is TauState.IDLE and not ch.wants_fit
    assert ch.fit_durations_s  # kept after the lock, for telemetry


def test_a_fit_result_of_a_restarted_identification_is_dropped(
        settings: SupervisorSettings) -> None:
    rows = trace()[: round(1.0 / TS)]  # past the onset and the excursion gate
    for restart in (False, True):
        ch = TauChannel(settings)
        run_tau(ch, rows, inline_fit=False)
        job = ch.take_fit_job()
        assert job is not None and not ch.wants_fit
        if restart:
            run_tau(ch, rows[:10], inline_fit=False)  # a new maneuver before the result came
        ch.apply_fit_result(job())
        assert len(ch.fit_durations_s) == (0 if restart else 1)
