"""Where a sweep's cells run: a local pool of worker processes (the default), or a Dask
distributed cluster (``--scheduler tcp://HOST:PORT``). Both are ``concurrent.futures`` executors
that :func:`run_jobs` feeds the same way, so the rows do not depend on which ran them.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from protocol.errors import ConfigError, LinkError
from protocol.numerics import ONE_THREAD
from rig.process import end_with_parent
from rig.sweep import cell
from rig.sweep.cell import STOPPED, CellJob, run_cell

POLL_S = 0.2  # how often the feeding loop looks at the stop request [s]
SCHEDULER_SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://")


def default_workers() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _local_worker_start(stop: Any) -> None:
    """A pool process: Ctrl-C is the sweep's to handle (its running cell ends at the next tick
    once the sweep sets ``stop``), and the process ends with the sweep however the sweep ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    end_with_parent()
    cell.stop_requested = stop.is_set


@dataclass
class Engine:
    """An open executor, what to call it in reports, and how to stop the cells it runs
    (``stop_running``: None when they cannot be stopped, as on a Dask cluster: they are
    abandoned)."""

    executor: cf.Executor
    description: str
    workers: int
    stop_running: Callable[[], None] | None = None


@contextlib.contextmanager
def open_engine(workers: int | None, scheduler: str | None,
                connect_timeout_s: float) -> Iterator[Engine]:
    """The executor for ``--workers`` / ``--scheduler`` (exclusive), closed on exit (pending cells
    cancelled, local processes ended)."""
    if scheduler:
        with _dask(scheduler, connect_timeout_s) as engine:
            yield engine
        return
    n = workers or default_workers()
    saved = {name: os.environ.get(name) for name in ONE_THREAD}
    os.environ.update(ONE_THREAD)  # the pool's processes start with it (lazily, on submit)
    context = multiprocessing.get_context("spawn")
    stop = context.Event()
    pool = cf.ProcessPoolExecutor(n, mp_context=context, initializer=_local_worker_start,
                                  initargs=(stop,))
    try:
        yield Engine(pool, f"local pool of {n} worker process{'es' if n > 1 else ''}", n,
                     stop.set)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@contextlib.contextmanager
def _dask(address: str, timeout_s: float) -> Iterator[Engine]:
    """A Dask distributed client on ``address`` and its concurrent.futures executor."""
    if not address.startswith(SCHEDULER_SCHEMES):
        raise ConfigError("--scheduler", "address", address,
                          "must be a Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    from distributed import Client

    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError) as err:
        raise LinkError(f"--scheduler {address}: no Dask scheduler answered within "
                        f"{timeout_s:g} s ({type(err).__name__}); start one with "
                        "`dask scheduler` and workers with `dask worker ADDRESS`") from None
    try:
        n = len(client.scheduler_info().get("workers", {}))
        executor = client.get_executor(pure=False)
        try:
            yield Engine(executor, f"Dask cluster at {address} ({n} workers)", n)
        finally:
            executor.shutdown(wait=False)
    finally:
        client.close()


def run_jobs(engine: Engine, jobs: list[CellJob], on_row: Callable[[dict[str, Any]], None],
             stop: Callable[[], bool]) -> bool:
    """Run every job on ``engine``, calling ``on_row`` with each row as it comes (in the order
    they finish). ``stop()`` true cancels what has not started and returns False once the
    running cells are in; True when every job ran."""
    pending = {engine.executor.submit(run_cell, job): job for job in jobs}
    stopped = False
    while pending:
        done, _ = cf.wait(pending, timeout=POLL_S, return_when=cf.FIRST_COMPLETED)
        for future in done:
            row = _row_of(future, pending.pop(future))
            if row.get("error") != STOPPED:
                on_row(row)
        if not stopped and stop():
            stopped = True
            for future in list(pending):
                if future.cancel():
                    pending.pop(future)
            if engine.stop_running is None:
                break  # cells on a cluster cannot be stopped: they are left to end there
            engine.stop_running()
    return not stopped


def _row_of(future: cf.Future, job: CellJob) -> dict[str, Any]:
    """The row a cell returned, or one recording how its worker failed (a worker lost, a cell
    that could not be sent)."""
    try:
        return future.result()
    except Exception as err:
        return {"index": job.index, "cell_id": job.cell_id, "passed": False, "stable": False,
                "error": f"{type(err).__name__}: {err}".replace("\n", " "), "worker": "",
                "wall_s": None}
