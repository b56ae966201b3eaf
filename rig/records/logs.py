"""A run folder's text logs, in ``logs/``: each process's output (``logs/<name>.log``, written by
rig.runs.orchestrator), ``logs/evaluate.log``, the traceback of whatever raised while the run
was simulated or evaluated, and ``logs/replay.log``, that of a ``hil replay`` of it that raised
(rig.runs.guard). Plain UTF-8 text, appended to, never rewritten.
"""

from __future__ import annotations

from pathlib import Path

LOGS = "logs"
"""The folder of a run folder's logs."""
EVALUATE_LOG = f"{LOGS}/evaluate.log"
"""The traceback of each exception raised while the run was simulated or evaluated (merge,
metrics, report, JUnit, --json), relative to the run folder."""
REPLAY_LOG = f"{LOGS}/replay.log"
"""The traceback of each ``hil replay`` of the run folder that raised, relative to it."""


def append(path: Path, text: str) -> Path:
    """Append ``text`` to the log ``path`` (its folder made when missing)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as fh:
        fh.write(text if text.endswith("\n") else text + "\n")
    return path
