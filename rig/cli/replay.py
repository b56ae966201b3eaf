"""``hil replay RUN_FOLDER``: the current controller build rerun on a HIL run's recorded sensors,
its set points diffed against the run's DRIVE_CMDs (rig.runs.replay; DESIGN §6).

Exit 0: every set point within ``--tolerance``; 1: one is not (the first divergent tick, the
largest difference and a plot of both series are given); 2: bad input (not a HIL run folder, a
missing file, a bad ``--set``); INCOMPLETE (3): the replay raised, its traceback is in the
folder's ``logs/replay.log`` and one line on stderr names it (rig.runs.guard). The folder's
``metrics.json`` is the HIL run's and stays as it was.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from protocol.errors import InputError
from protocol.timing import TS_S
from rig.cli.summary import INCOMPLETE
from rig.records import logs
from rig.runs.guard import catching

DEFAULT_TOLERANCE_RAD = 1e-9
PLOT_NAME = "replay.png"


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser("replay", help="rerun the controller on a HIL run's recorded "
                              "sensors and diff its set points against the recorded ones")
    p.add_argument("folder", metavar="RUN_FOLDER", help="a run folder written by hil run")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="change the replayed controller's configuration (repeatable)")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE_RAD, metavar="RAD",
                   help=f"largest |Δθm*| that counts as the same (default "
                        f"{DEFAULT_TOLERANCE_RAD:g} rad)")
    p.add_argument("--plot", default=None, metavar="FILE",
                   help=f"where the plot of a divergence goes (default RUN_FOLDER/{PLOT_NAME})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rig.runs.replay_plot import FORMATS

    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise InputError(f"--tolerance {args.tolerance:g}: must be a finite number >= 0 [rad]")
    folder = Path(args.folder)
    plot = Path(args.plot) if args.plot else folder / PLOT_NAME
    if plot.suffix.lower() not in FORMATS:
        raise InputError(f"--plot {plot}: unknown format; use one of {', '.join(FORMATS)}")
    if args.plot and not plot.absolute().parent.is_dir():
        raise InputError(f"--plot {plot}: no such folder {plot.absolute().parent}")
    with catching("replay", lambda: folder.resolve() / logs.REPLAY_LOG) as caught:
        return _replay(args, folder, plot)
    assert caught.failure is not None
    print(caught.failure.line(), file=sys.stderr, flush=True)
    return INCOMPLETE


def _replay(args: argparse.Namespace, folder: Path, plot: Path) -> int:
    """Replay ``folder``, print how its set points compare, plot a divergence; the exit code."""
    from rig.runs.replay import replay
    from rig.runs.replay_plot import plot_replay

    start = time.perf_counter()
    out = replay(folder, args.overrides)
    wall_s = time.perf_counter() - start
    _notes(out)
    delta = out.delta
    worst = int(np.nanargmax(np.nan_to_num(delta, nan=np.inf)))
    held = sum(out.held)
    print(f"hil replay {folder}: {len(delta)} set points compared ({len(delta) - held} steps, "
          f"{held} held outputs) in {wall_s:.1f} s; {out.not_on_bus} steps' commands not in the "
          f"bus log (lost on the link, or sent after it ended)")
    first = out.first_beyond(args.tolerance)
    at = f" at tick {out.tick[worst]} ({out.segment[worst]})" if delta[worst] > 0 else ""
    print(f"max |Δθm*| = {delta[worst]:.6g} rad{at}; tolerance {args.tolerance:g} rad")
    if first is None:
        print("the replayed set points match the recorded ones")
        return 0
    print(f"DIVERGED: first at tick {out.tick[first]} ({out.segment[first]}, due at tick "
          f"{out.due[first]}, {out.due[first] * TS_S:.3f} s of rig time): replayed "
          f"{out.replayed[first]:.6g} rad, recorded {out.recorded[first]:.6g} rad")
    try:
        plot_replay(plot, out, f"hil replay {folder.name} {' '.join(args.overrides)}", first)
    except OSError as err:
        raise InputError(f"--plot {plot}: cannot be written ({err.strerror})") from None
    print(f"plot: {plot}")
    return 1


def _notes(out: Any) -> None:
    """What the user should know about the inputs, on stderr."""
    if out.filled:
        print(f"note: the run's config.toml lacks {', '.join(out.filled)}: the bundled defaults "
              f"are used", file=sys.stderr)
    if out.sensor_mismatches:
        print(f"note: {out.sensor_mismatches} steps' sensors are not the bus log's "
              f"(the log's were used where it had them)", file=sys.stderr)
    if out.schedule_mismatches:
        print(f"note: {out.schedule_mismatches} steps found the controller at another core "
              f"tick than recorded (the fill/coast rule changed?)", file=sys.stderr)
