"""Delay fits in a worker process (controller.fitting): the job pickles and gives the same fit."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from controller.core import ControllerCore
from controller.fitting import WORKER_NICE, FitRunner, start_worker
from tests.conftest import REPO
from tests.controller.sil import NOMINAL, load_cfg, simulate, variant

WANTED_FIT = 10  # take the 10th wanted fit of the first maneuver (well after motion onset)


def first_maneuver_job() -> Any:
    held: dict[str, Any] = {"wanted": 0}

    def on_tick(k: int, core: ControllerCore) -> None:
        sup = core.supervisor
        if "job" not in held and sup.wants_fit:
            held["wanted"] += 1
            if held["wanted"] == WANTED_FIT:
                held["job"] = sup.take_fit_job()

    simulate(load_cfg(), variant(NOMINAL, moves=1, t_end_s=3.0),
             inline_fit=False, on_tick=on_tick)
    return held["job"]


class OneJob:
    """The supervisor's side of FitRunner for one job: wants it once, records what comes back."""

    def __init__(self, job: Any) -> None:
        self.job, self.wants_fit, self.inline_fit = job, True, True
        self.results: list[Any] = []

    def take_fit_job(self) -> Any:
        self.wants_fit = False
        return self.job

    def apply_fit_result(self, result: Any) -> None:
        self.results.append(result)


def test_a_fit_in_the_worker_process_equals_the_fit_in_this_one() -> None:
    job = first_maneuver_job()
    gen, here = job()
    assert here.estimate.valid, "the job is taken after motion onset: it fits"
    owner = OneJob(job)
    runner = FitRunner(owner, "process")
    assert owner.inline_fit is False, "the supervisor leaves its fits to the runner"
    assert not runner.ready, "spawning the worker takes seconds"
    try:
        end = time.monotonic() + 60.0  # spawning the worker imports numpy and scipy
        while not owner.results and time.monotonic() < end:
            runner.submit_if_wanted()
            runner.poll()
            time.sleep(0.01)
    finally:
        runner.close()
    assert runner.ready and runner.skipped > 0, "wanted while warming up: skipped, not waited"
    assert len(owner.results) == 1
    gen_there, there = owner.results[0]
    assert gen_there == gen
    assert there.estimate == here.estimate
    assert there.rel_residual == pytest.approx(here.rel_residual, rel=1e-12)
    assert runner.stats()["fits"] == 1 and runner.stats()["runner"] == "process"


def test_an_unknown_runner_is_refused() -> None:
    with pytest.raises(ValueError, match="fit runner 'gpu'"):
        FitRunner(OneJob(None), "gpu")


HOLDER = """
import sys, time
from controller.fitting import FitRunner
class Owner:
    inline_fit, wants_fit = False, False
runner = FitRunner(Owner(), "process")
assert runner.wait_ready(60.0)
print(*(p.pid for p in runner._pool._processes.values()), flush=True)
time.sleep(120)
"""


def test_a_killed_controller_leaves_no_fit_worker_behind() -> None:
    """The worker process ends with the process that started it, even when that one is killed
    (SIGKILL runs none of its clean-up)."""
    holder = subprocess.Popen([sys.executable, "-c", HOLDER], cwd=REPO, stdout=subprocess.PIPE,
                              text=True)
    try:
        (worker,) = map(int, holder.stdout.readline().split())
        assert _alive(worker)
    finally:
        holder.kill()
        holder.wait(10)
    end = time.monotonic() + 10.0
    while _alive(worker) and time.monotonic() < end:
        time.sleep(0.05)
    assert not _alive(worker), f"fit worker {worker} outlived its controller"


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie, dead but not yet reaped, counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def test_the_fit_worker_yields_the_cpu_to_the_loop() -> None:
    """The worker process runs niced by WORKER_NICE below the controller, at normal scheduling
    even when the controller has a real-time one."""
    pool, warm_up = start_worker()
    try:
        assert warm_up.result(60) is None
        assert pool.submit(os.nice, 0).result(60) == min(19, os.nice(0) + WORKER_NICE)
        assert pool.submit(os.sched_getscheduler, 0).result(60) == os.SCHED_OTHER
    finally:
        pool.shutdown()


@pytest.mark.parametrize("seed", range(30))
def test_the_fit_basis_is_numpy_s_qr_bit_for_bit(seed) -> None:
    """controller.estimator_delay.fit.orthonormal_columns calls numpy's QR gufuncs directly:
    the same bits as np.linalg.qr's Q, on the fit's own bases and on random matrices."""
    from controller.estimator_delay.fit import free_response_basis, orthonormal_columns

    rng = np.random.default_rng(seed)
    n, mu = int(rng.integers(4, 2000)), float(rng.uniform(0.005, 0.5))
    basis = free_response_basis.__wrapped__(n, mu, 0.002)
    x = np.arange(n) * (0.002 / mu)
    expected = np.linalg.qr(np.column_stack((np.ones(n), np.exp(-x), x * np.exp(-x))))[0]
    assert basis.tobytes() == expected.tobytes()
    a = rng.normal(size=(n, int(rng.integers(1, 4))))
    assert orthonormal_columns(a.copy()).tobytes() == np.linalg.qr(a)[0].tobytes()
