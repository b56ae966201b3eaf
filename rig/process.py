"""What every long-running rig process shares (emulator, gateway, controller, console, bench):
real-time tuning of its scheduling, stopping on SIGINT / SIGTERM, timestamped log lines.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from typing import NoReturn

PR_SET_TIMERSLACK, PR_SET_PDEATHSIG = 29, 1
MCL_CURRENT, MCL_FUTURE = 1, 2
PARENT_ENV = "HIL_PARENT_PID"
"""Set by ``hil run`` for the processes it starts: the pid they must not outlive."""


def die_with_parent() -> None:
    """When started by ``hil run`` (PARENT_ENV), end with it: SIGTERM (a clean stop) when it
    ends, however it ends (Linux's parent-death signal), and exit at once if it is already gone.
    The variable is not passed on to this process's own children."""
    parent = os.environ.pop(PARENT_ENV, None)
    if parent is None:
        return
    end_with_parent()
    if os.getppid() != int(parent):
        sys.exit(3)


def end_with_parent() -> None:
    """Ask Linux to SIGTERM this process when its parent ends (no-op where it cannot)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def tune_for_realtime(priority: int = 0, all_threads: bool = False) -> list[str]:
    """Lock memory, cut the timer slack and, when ``priority`` > 0, ask for SCHED_FIFO (for the
    calling thread, or with ``all_threads`` for every thread of the process, e.g. the Zenoh
    threads that feed it; threads and processes started later inherit it).

    Locking matters on hosts that page out cold memory (e.g. DAMON pageout): a page fault on the
    tick path stalls the clock for milliseconds. Returns what worked.
    """
    done = []
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            done.append("memory locked")
        if libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
            done.append("timer slack 1 ns")
    except OSError:
        pass
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            done.append(f"SCHED_FIFO {priority}")
        except (OSError, AttributeError):
            return done
        for tid in os.listdir("/proc/self/task") if all_threads else ():
            try:
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
            except OSError:
                pass  # a thread that has ended since
    return done


class Interrupts:
    """SIGINT and SIGTERM for a command that must keep its results: a signal is only noted
    (``interrupted`` names the first one, None before); the work in progress polls it and stops
    at its next step, and the results are still written."""

    def __init__(self) -> None:
        self.interrupted: str | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, number: int, _frame: object) -> None:
        self.interrupted = self.interrupted or signal.Signals(number).name

    def __call__(self) -> bool:
        """True once a signal came."""
        return self.interrupted is not None


def leave(code: int) -> NoReturn:
    """End this process with ``code`` once its work is done and written, without the
    interpreter's finalization: Zenoh's runtime threads may still call into Python while it
    finalizes, and glibc then aborts the process ("FATAL: exception not rethrown", SIGABRT).
    The exit handlers run first (multiprocessing's cleanup of a fit worker's queues)."""
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def stop_on_signals(stop: Callable[[], None]) -> None:
    """Call ``stop()`` (which must be safe in a signal handler) on SIGINT and SIGTERM."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop())


def log_line(text: str) -> None:
    """One log line on stdout with the wall-clock time, written at once (threads may log at the
    same time)."""
    now = time.time()
    sys.stdout.write(f"{time.strftime('%H:%M:%S', time.localtime(now))}."
                     f"{int(now % 1 * 1000):03d} {text}\n")
    sys.stdout.flush()


def stop_child(proc: subprocess.Popen, timeout_s: float) -> int:
    """Ask a child process to stop (SIGTERM), wait ``timeout_s`` [s] for it, then kill it;
    its exit status."""
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()
