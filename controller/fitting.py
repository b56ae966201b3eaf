"""Delay fits beside the tick loop (MATH.md §3: the exact-delay fit is O(N), 1-5 ms here).

The tick thread takes a fit job (a picklable snapshot of the samples and the warm start) when the
supervisor wants one, a worker runs it, and the tick thread applies the result at its next poll,
so a fit never holds a controller step. ``estimator.fit_runner`` says where the worker is:

- ``process`` (default): one worker process. The fit's numpy work then never competes with the
  tick thread and the bus callbacks for the GIL (in a thread, fits took 35 ms median on the rig
  instead of 0.4 ms, and the tick loop fell behind its sensors).
- ``thread``: one worker thread (the interpreter's switch interval is cut to 0.5 ms).
- ``inline``: in the tick thread, inside the step (the SIL loop's way).

The worker's timing is the only non-determinism of the controller process, so the runner reports
each fit job's fate with the supervisor's tick count at that moment (``on_event(core_tick,
event)``, event in FIT_EVENTS): ``taken`` (the job's snapshot was taken, after that tick's step),
``applied`` (its result installed, between two steps) or ``failed`` (the worker failed: fits run
inline from then on). ``hil replay`` (rig.runs.replay) repeats them at the same ticks.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any

RUNNERS = ("process", "thread", "inline")
TAKEN, APPLIED, FAILED = FIT_EVENTS = ("taken", "applied", "failed")
SWITCH_INTERVAL_S = 0.0005
PR_SET_PDEATHSIG = 1
WORKER_NICE = 10
"""The fit worker's nice value: a fit (tens of ms of CPU) yields to the controller's loop, which
otherwise falls behind the link on a small host, whose late set points then look like delay."""


def _timed(job: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    result = job()
    return result, time.perf_counter() - start


def _warm_up() -> None:
    """Import the fit's modules in the worker before the first job needs them: the fit problem
    and the supervisor's job tagging."""
    import controller.estimator_delay.fit  # noqa: F401
    import controller.supervisor.tau  # noqa: F401


def _die_with(parent_pid: int) -> None:
    """Worker initializer: the worker ends when the controller process that started it ends
    (Linux's parent-death signal), so a killed controller leaves no fit worker behind; it ends at
    once if that process is already gone. It runs at normal scheduling (not the controller's
    real-time one, if any), niced by WORKER_NICE."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(0)
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.nice(WORKER_NICE)
    except (OSError, AttributeError):
        pass


def _executor(runner: str) -> Executor | None:
    """The worker of the ``thread`` runner (None: ``inline``)."""
    if runner == "thread":
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        return ThreadPoolExecutor(max_workers=1, thread_name_prefix="delay-fit")
    if runner == "inline":
        return None
    raise ValueError(f"fit runner {runner!r}: must be one of {', '.join(RUNNERS)}")


def start_worker() -> tuple[Executor, Future]:
    """The ``process`` runner's worker, started now and importing the fit's modules: a process
    that starts it first thing hands it to its FitRunner later, and the worker's start overlaps
    the process's own."""
    pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_die_with, initargs=(os.getpid(),))
    return pool, pool.submit(_warm_up)


class FitRunner:
    """Runs ``supervisor``'s delay fits in one worker (``runner`` in RUNNERS), one at a time;
    ``on_event`` gets (core tick, event) for each FIT_EVENTS event (module docstring);
    ``started`` is a worker from :func:`start_worker` for the ``process`` runner."""

    def __init__(self, supervisor: Any, runner: str = "process",
                 on_event: Callable[[int, str], None] | None = None,
                 started: tuple[Executor, Future] | None = None) -> None:
        self.supervisor = supervisor
        self.on_event = on_event
        self.runner = runner
        self._future: Future | None = None
        if runner == "process":
            self._pool, self._future = started or start_worker()
        else:
            self._pool = _executor(runner)
            if started is not None:
                started[0].shutdown(wait=False, cancel_futures=True)
        self.offloaded = self._pool is not None
        supervisor.inline_fit = not self.offloaded
        self._warm = runner != "process"
        self.durations_s: list[float] = []
        self.skipped = self.failures = 0

    def submit_if_wanted(self) -> None:
        """Start the wanted fit unless one is running (then the next wanted one catches up)."""
        if not (self.offloaded and self.supervisor.wants_fit):
            return
        if self._future is not None and not self._poll_warm_up():
            self.skipped += 1
            return
        job = self.supervisor.take_fit_job()
        if job is not None:
            self._future = self._pool.submit(_timed, job)
            self._event(TAKEN)

    @property
    def ready(self) -> bool:
        """The worker has started and imported the fit's modules (or there is none, or it
        failed: the fits then go inline)."""
        return self._warm

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s`` [s]) for the worker to have started and imported the
        fit's modules, so its start does not take the CPU from the first moves; True when it
        has (or there is none, or it failed: then the fits go inline)."""
        if self._future is not None:
            try:
                self._future.result(timeout_s)
            except TimeoutError:
                return False
            except Exception:  # noqa: BLE001, S110 - poll() reports it and falls back
                pass
            self.poll()
        return True

    def poll(self) -> None:
        """Apply a finished fit (tick thread). A worker that failed (a crashed process, an error
        in the fit) is reported once and the fits go inline from then on."""
        if self._future is not None and self._future.done():
            future, self._future = self._future, None
            try:
                outcome = future.result()
            except Exception as err:  # noqa: BLE001 - any failure of the worker
                self._fall_back(err)
                return
            if outcome is None:
                self._warm = True
                return  # the warm-up
            result, elapsed = outcome
            self.durations_s.append(elapsed)
            self.supervisor.apply_fit_result(result)
            self._event(APPLIED)

    def _event(self, event: str) -> None:
        if self.on_event is not None:
            self.on_event(self.supervisor.tick, event)

    def _fall_back(self, err: BaseException) -> None:
        print(f"controller: delay fits in the {self.runner} worker failed "
              f"({type(err).__name__}: {err}); fitting inline from now on", file=sys.stderr,
              flush=True)
        self.failures += 1
        self.runner, self.offloaded, self._warm = "inline", False, True
        self.supervisor.inline_fit = True
        self._event(FAILED)
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def _poll_warm_up(self) -> bool:
        """True when nothing is running any more (a finished fit is applied first)."""
        self.poll()
        return self._future is None

    def stats(self) -> dict[str, Any]:
        import numpy as np

        d = np.array(self.durations_s) * 1e3
        base = {"runner": self.runner, "fits": int(d.size), "skipped": self.skipped,
                "failures": self.failures}
        if d.size == 0:
            return base
        return {**base, "p50_ms": float(np.median(d)), "max_ms": float(d.max())}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
