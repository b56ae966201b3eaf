"""The scripted console is reniced once it is alive, every thread of it: Linux's nice is per
thread, and by then the console runs Zenoh's threads beside its main one."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from rig.runs.orchestrator import BACKGROUND_NICE, _renice

THREADS = """\
import threading, time
for _ in range(3):
    threading.Thread(target=time.sleep, args=(30,), daemon=True).start()
print("up", flush=True)
time.sleep(30)
"""


def _nice_of_each_thread(pid: int) -> list[int]:
    tasks = sorted(Path(f"/proc/{pid}/task").iterdir())
    return [int(t.joinpath("stat").read_text().rsplit(")", 1)[1].split()[16]) for t in tasks]


def test_every_thread_of_a_running_process_is_reniced():
    proc = subprocess.Popen([sys.executable, "-c", THREADS], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        before = _nice_of_each_thread(proc.pid)
        assert len(before) == 4 and set(before) == {0}
        _renice(proc.pid, BACKGROUND_NICE)
        assert _nice_of_each_thread(proc.pid) == [BACKGROUND_NICE] * 4
    finally:
        proc.kill()
        proc.wait()


def test_a_process_that_ended_is_left_alone():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    time.sleep(0.05)
    _renice(proc.pid, BACKGROUND_NICE)  # no error
