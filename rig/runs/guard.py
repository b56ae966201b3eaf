"""A run is never lost to an exception (README "Exit codes"). Whatever raises once a run has
started (its simulation in ``hil sim``, the merge of its records, its metrics, its plots and
report, its table, its JUnit file or ``--json`` summary) ends that work, not the command.

The run folder then gets ``metrics.json`` cut short with ``error`` (one line: the exception's
type, message and innermost frame, :func:`one_line`) and ``reason`` (``<stage> failed:
<error>``), ``logs/evaluate.log`` the traceback, and a ``report.html`` that says so; what was
written before stays (trace.csv, bus.log, the moves scored, the figures drawn). The command
exits INCOMPLETE (3) with one line on stderr naming the log (:func:`told`, rig.cli.summary).

A HilError is not caught: it is input the user can act on (one line, exit 2, rig.cli.main).
A sweep's cell records the same one line in its row (rig.sweep.cell); ``hil replay`` catches
with :func:`catching` into its own log (rig.cli.replay).
"""

from __future__ import annotations

import contextlib
import os
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocol.errors import HilError
from rig.records import html, jsondoc, logs

EVALUATION = "evaluation"
SIMULATION = "simulation"
EMPTY: dict[str, Any] = {"passed": False, "expectations": [], "moves": [], "estimates": {},
                         "events": [], "timing": {}}
"""What a failed run's body holds at least (the keys the report, the table and JUnit read)."""


def one_line(err: BaseException) -> str:
    """``Type: message (at file.py:line in function)``: an exception and its innermost frame on
    one line (a reason, a sweep's results row)."""
    frames = traceback.extract_tb(err.__traceback__) if err.__traceback__ else []
    where = (f" (at {os.path.basename(frames[-1].filename)}:{frames[-1].lineno} in "
             f"{frames[-1].name})" if frames else "")
    return f"{type(err).__name__}: {err}{where}".replace("\n", " ")


def told(reason: str, log: Path | None) -> str:
    """The one line on stderr for a run or replay that failed with ``reason``."""
    return f"error: {reason}; " + (f"traceback in {log}" if log else "no traceback written")


@dataclass
class Failure:
    """An exception caught in ``stage``: its one line, and the log holding its traceback (None
    when that log could not be written)."""

    stage: str
    error: str
    log: Path | None

    @property
    def reason(self) -> str:
        return f"{self.stage} failed: {self.error}"

    def line(self) -> str:
        return told(self.reason, self.log)


class Caught:
    """What :func:`catching` caught (``failure`` None: nothing raised)."""

    failure: Failure | None = None


@contextlib.contextmanager
def catching(stage: str, log: Callable[[], Path]) -> Iterator[Caught]:
    """Run the ``with`` block; an exception it raises (a HilError aside) ends the block and is
    kept in the Caught yielded, its traceback appended to the file ``log()``."""
    caught = Caught()
    try:
        yield caught
    except HilError:
        raise
    except Exception as err:
        path = log()
        text = (f"{time.strftime('%Y-%m-%d %H:%M:%S')} {stage} failed:\n"
                + "".join(traceback.format_exception(err)))
        try:
            logs.append(path, text)
        except OSError:
            caught.failure = Failure(stage, one_line(err), None)
        else:
            caught.failure = Failure(stage, one_line(err), path)


class RunRecord:
    """A run's ``metrics.json`` body as far as it got (``body``: shared with the caller, not a
    copy) and its folder (``folder``: a path, or a function making it at first use).

    Each stage of the run runs in :meth:`guard`; the first that raises marks the body failed,
    and every failure writes the body and a report at once (later stages still run only if the
    caller says so)."""

    def __init__(self, body: dict[str, Any], folder: Path | Callable[[], Path]) -> None:
        self.body = body
        self._folder = folder if isinstance(folder, Path) else None
        self._make = None if isinstance(folder, Path) else folder
        self.failure: Failure | None = None

    @property
    def folder(self) -> Path:
        if self._folder is None:
            assert self._make is not None
            self._folder = self._make()
        return self._folder

    @property
    def log(self) -> Path:
        return self.folder / logs.EVALUATE_LOG

    @contextlib.contextmanager
    def guard(self, stage: str = EVALUATION) -> Iterator[None]:
        """Run the ``with`` block as ``stage``; if it raises, it ends there and the run fails."""
        with catching(stage, lambda: self.log) as caught:
            yield
        if caught.failure is not None:
            self._failed(caught.failure)

    def _failed(self, failure: Failure) -> None:
        """Mark the body failed (the first failure is its reason; a later one is only logged)
        and write it: metrics.json, report.html."""
        self.failure = self.failure or failure
        if not self.body.get("error"):
            earlier = self.body.get("reason") if self.body.get("cut_short") else None
            self.body.update(cut_short=True, passed=False, error=failure.error,
                             reason=f"{earlier}; {failure.reason}" if earlier else failure.reason)
            if failure.log is not None:
                self.body["error_log"] = logs.EVALUATE_LOG
            for key, empty in EMPTY.items():
                self.body.setdefault(key, empty)
        with catching(f"writing {jsondoc.METRICS}", lambda: self.log):
            jsondoc.write(self.folder / jsondoc.METRICS, self.body)
        with catching(f"writing {html.REPORT}", lambda: self.log) as caught:
            _report(self.folder, self.body)
        if caught.failure is not None:
            with catching(f"writing a plain {html.REPORT}", lambda: self.log):
                _plain_report(self.folder, self.body)


def _report(folder: Path, body: dict[str, Any]) -> None:
    """The run's report from what it has: the body and the figures drawn before the failure."""
    from rig.runs.report import write_html

    write_html(folder / html.REPORT, body,
               sorted(p for p in folder.iterdir() if p.suffix in html.MIME))


def _plain_report(folder: Path, body: dict[str, Any]) -> None:
    """A report that needs nothing but the body's reason: for when the report's code fails."""
    log = body.get("error_log")
    parts = [f"<h1>{html.e(body.get('scenario', 'run'))} ({html.e(body.get('mode', ''))}): "
             "INCOMPLETE</h1>", f"<p><b>Cut short:</b> {html.e(body.get('reason', ''))}</p>",
             f'<p>Traceback: <a href="{html.href(log)}">{html.e(log)}</a></p>' if log else ""]
    html.write_page(folder / html.REPORT, str(body.get("scenario", "run")), parts)
