"""A Dask distributed cluster of real processes on this host (``dask scheduler`` and ``dask
worker``, as one would start them on several hosts), for the tests and the scaling benchmark:
started, waited for, and stopped with nothing left running."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from protocol.errors import LinkError
from rig.process import stop_child
from rig.sweep.engine import ONE_THREAD

START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 10.0


def dask_command() -> list[str]:
    """The ``dask`` command of this environment."""
    beside = Path(sys.executable).with_name("dask")
    found = str(beside) if beside.exists() else shutil.which("dask")
    if not found:
        raise LinkError("the dask command is not installed (pip install distributed)")
    return [found]


class LocalDaskCluster:
    """``with LocalDaskCluster(port, workers=2, logs=DIR) as address:`` a scheduler on
    127.0.0.1:``port`` and ``workers`` single-threaded worker processes."""

    def __init__(self, port: int, workers: int, logs: Path) -> None:
        self.address = f"tcp://127.0.0.1:{port}"
        self.port, self.workers, self.logs = port, workers, logs
        self._procs: list[subprocess.Popen] = []

    def __enter__(self) -> str:
        self.logs.mkdir(parents=True, exist_ok=True)
        dask = dask_command()
        try:
            self._start(dask + ["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                "--no-dashboard"], "scheduler")
            for i in range(self.workers):
                self._start(dask + ["worker", self.address, "--nthreads", "1", "--nworkers", "1",
                                    "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                            f"worker-{i}")
            self._wait_for_workers()
        except BaseException:
            self.__exit__()
            raise
        return self.address

    def _start(self, argv: list[str], name: str) -> None:
        log = (self.logs / f"dask-{name}.log").open("w")
        env = {**os.environ, **ONE_THREAD}
        self._procs.append(subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env))

    def _wait_for_workers(self) -> None:
        from distributed import Client

        deadline = time.monotonic() + START_TIMEOUT_S
        with Client(self.address, timeout=START_TIMEOUT_S) as client:
            while len(client.scheduler_info().get("workers", {})) < self.workers:
                if time.monotonic() > deadline or any(p.poll() is not None for p in self._procs):
                    raise LinkError(f"the Dask cluster at {self.address} did not come up with "
                                    f"{self.workers} workers (logs: {self.logs})")
                time.sleep(0.2)

    def __exit__(self, *exc: object) -> None:
        for proc in reversed(self._procs):  # workers first, then the scheduler
            stop_child(proc, STOP_TIMEOUT_S)
        self._procs.clear()
