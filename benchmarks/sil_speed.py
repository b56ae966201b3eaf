"""Benchmark of the SIL's speed (``hil sim``, rig.runs.sil.simulate): real-time factor and where a
tick's time goes.

Run: ``.venv/bin/python benchmarks/sil_speed.py [SCENARIO] [--runs N] [--set KEY=VALUE ...]``
(a benchmark, not a test; prints tables, no pass/fail). SCENARIO defaults to paper-nominal.
It measures one sweep worker: the numerics on one thread, as ``hil sweep`` runs its cells
(rig.sweep.engine.ONE_THREAD; the script starts itself again with it when the environment lacks
it); ``--blas-threads`` keeps the BLAS's own threads instead (a loaded host: far slower, the
plant's small matrix product included).

* Real-time factor of N runs per mode (median, min, max), the compiled modules
  (protocol.compiled) against the pure-Python ones, alternating, each run in a new process after
  a warm-up run: "loop" is simulated time over the wall time of
  the tick loop (what ``hil sim`` reports as ``sim.realtime_factor``); "cell" over the wall time
  of the whole ``simulate()`` call (building the controller and the trace columns too: what one
  cell of a sweep costs before its metrics).
* The profiles run on the pure-Python modules (the profiler does not see compiled code).
* Profile of one more run under cProfile: the time of every function is given to the component
  whose module it is in (COMPONENTS); the time of any other code (numpy, scipy, the standard
  library, protocol helpers) goes to its callers in proportion to the time it spent for each.
  The µs per tick are the shares times the median unprofiled cell wall time per tick. cProfile
  adds a cost to every call (~0.3–1 µs on a shared host), so its shares overstate components
  that make many small calls (calls/tick) against arithmetic-heavy ones (Smith predictor, D^α,
  the plant's matrix step).
* Timed calls of one more run: the entry points of each component (ENTRY_POINTS) timed on the
  wall clock around each call, the timed calls inside them taken off, and the timing's own cost
  (measured on empty calls just before) too; far fewer timed calls than cProfile's, so closer to
  the unprofiled costs. The rest is the unprofiled µs per tick minus the components'.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import json
import os
import pstats
import statistics
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from protocol import compiled  # noqa: E402
from protocol.timing import TS_S  # noqa: E402
from rig import config, scenario  # noqa: E402
from rig.runs.sil import simulate  # noqa: E402
from rig.sweep.engine import ONE_THREAD  # noqa: E402

COMPONENTS = (  # (label, module paths relative to the repository), first match wins
    ("SIL loop (rig/runs/sil.py)", ("rig/runs/sil.py",)),
    ("Smith predictor (controller/smith.py)", ("controller/smith.py",)),
    ("D^α (controller/fractional.py)", ("controller/fractional.py",)),
    ("exact-delay fits (estimator_delay/fit.py)", ("controller/estimator_delay/fit.py",)),
    ("delay estimator's samples (estimator_delay/)", ("controller/estimator_delay/",)),
    ("supervisor, ω estimator, sentinels", ("controller/supervisor/", "controller/sentinel.py",
                                            "controller/estimator_frequency.py",
                                            "controller/operators.py",
                                            "controller/identify.py")),
    ("controller core (controller/core.py)", ("controller/core.py",)),
    ("set-point limiter (controller/commander.py)", ("controller/commander.py",)),
    ("plant (emulator/plant.py)", ("emulator/plant.py",)),
    ("sensors (emulator/sensors.py)", ("emulator/sensors.py",)),
    ("drive, set-point queue (emulator/drive.py)", ("emulator/drive.py",)),
    ("delay lines (rig/link/delayline.py)", ("rig/link/delayline.py",)),
    ("scenario reference (rig/scenario.py)", ("rig/scenario.py",)),
)
OTHER = "other"
ENTRY_POINTS = (  # (component, "module:Class.attribute ..."): timed around each call
    ("Smith predictor", "controller.smith:SmithPredictor.step"),
    ("D^α", "controller.fractional:FractionalDerivative.update"),
    ("supervisor step, without the fits", "controller.supervisor.supervisor:Supervisor.step"),
    ("exact-delay fits (inline)", "controller.supervisor.tau:TauChannel.run_fit"),
    ("controller core, trace row", "controller.core:ControllerCore.step ControllerCore.trace_row"),
    ("set-point limiter", "controller.commander:SetPointLimiter.limit"),
    ("delay lines", "rig.link.delayline:DelayLine.push DelayLine.pop_released DelayLine.pop_due"),
    ("drive", "emulator.drive:Drive.plausible Drive.command Drive.tick"),
    ("set-point queue", "emulator.drive:SetPointQueue.push SetPointQueue.take"),
    ("plant", "emulator.plant:FlexibleLinkPlant.step FlexibleLinkPlant.readings "
              "FlexibleLinkPlant.theta_m FlexibleLinkPlant.theta_t FlexibleLinkPlant.gauge_torque"),
    ("sensors", "emulator.sensors:Encoder.read GaugeAmplifier.read GaugeAmplifier.advance"),
)
REST = "the rest: SIL loop, setup, trace columns"


def run_once(cfg: dict, scen: scenario.Scenario) -> tuple[float, float]:
    """(loop real-time factor, cell real-time factor) of one run."""
    start = time.perf_counter()
    result = simulate(cfg, scen)
    cell_s = time.perf_counter() - start
    return result.realtime_factor, scen.duration_s / cell_s


def _component(filename: str) -> str | None:
    """The COMPONENTS label of a source file, None when it is not one of them."""
    path = Path(filename)
    if not path.is_absolute() or REPO not in path.parents:
        return None
    rel = path.relative_to(REPO).as_posix()
    return next((label for label, prefixes in COMPONENTS
                 if any(rel.startswith(p) for p in prefixes)), None)


def component_costs(stats: pstats.Stats) -> dict[str, tuple[float, float]]:
    """(own time [s], calls) per component; other code's are split among its callers."""
    table = stats.stats  # type: ignore[attr-defined]
    shares: dict[tuple, dict[str, float]] = {}

    def owner(func: tuple, visiting: frozenset) -> dict[str, float]:
        if func in shares:
            return shares[func]
        label = _component(func[0])
        if label is not None:
            return {label: 1.0}
        callers = table.get(func, (0, 0, 0.0, 0.0, {}))[4]
        total = sum(c[2] for c in callers.values())
        out: dict[str, float] = {}
        if func in visiting or total <= 0.0:
            return {OTHER: 1.0}
        for caller, c in callers.items():
            for name, part in owner(caller, visiting | {func}).items():
                out[name] = out.get(name, 0.0) + part * c[2] / total
        shares[func] = out
        return out

    costs: dict[str, tuple[float, float]] = {}
    for func, (_, calls, tottime, _, _) in table.items():
        for name, part in owner(func, frozenset()).items():
            seconds, count = costs.get(name, (0.0, 0.0))
            costs[name] = (seconds + part * tottime, count + part * calls)
    return costs


def profile(cfg: dict, scen: scenario.Scenario) -> dict[str, tuple[float, float]]:
    """Component costs (:func:`component_costs`) of one simulate() call under cProfile."""
    prof = cProfile.Profile()
    prof.runcall(simulate, cfg, scen)
    return component_costs(pstats.Stats(prof))


def print_profile(costs: dict[str, tuple[float, float]], us_per_tick: float, ticks: int) -> None:
    """The component table, largest first: share of the profiled time, that share of the
    unprofiled µs per tick, and calls per tick (cProfile charges each call alike, so its shares
    overstate call-heavy components against arithmetic-heavy ones)."""
    total_s = sum(s for s, _ in costs.values())
    print(f"\n{'component':<46}{'share':>8}{'µs/tick':>9}{'calls/tick':>12}")
    for name, (s, c) in sorted(costs.items(), key=lambda kv: -kv[1][0]):
        share = s / total_s
        print(f"{name:<46}{share * 100:>7.1f}%{share * us_per_tick:>9.1f}{c / ticks:>12.1f}")
    calls = sum(c for _, c in costs.values())
    print(f"{'total':<46}{100.0:>7.1f}%{us_per_tick:>9.1f}{calls / ticks:>12.1f}")


class EntryTimer:
    """Own wall time [ns] and calls per component of ENTRY_POINTS: each call is timed, and the
    time of the timed calls inside it is taken off. The timing's own cost is taken off too, as
    measured on empty calls just before (:meth:`calibrate`)."""

    def __init__(self) -> None:
        self.own_ns: Counter[str] = Counter()
        self.calls: Counter[str] = Counter()
        self.inner_calls: Counter[str] = Counter()  # timed calls made inside a component's own
        self._stack: list[list[Any]] = []  # [label, time of the timed calls inside it]
        self.cost_in_ns = self.cost_out_ns = 0.0

    def wrap(self, label: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` timed as part of component ``label``."""
        clock, stack = time.perf_counter_ns, self._stack

        def timed(*args: Any, **kwargs: Any) -> Any:
            stack.append([label, 0])
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                spent = clock() - start
                _, inner = stack.pop()
                self.own_ns[label] += spent - inner
                self.calls[label] += 1
                if stack:
                    stack[-1][1] += spent
                    self.inner_calls[stack[-1][0]] += 1

        return timed

    def calibrate(self, n: int = 100_000) -> None:
        """The cost a timed call adds inside it (cost_in_ns) and to its caller (cost_out_ns), on
        a call with the arguments of a typical entry point (two positional, one keyword)."""
        probe = EntryTimer()
        inner = probe.wrap("inner", lambda a, b, c=None: None)

        def outer() -> None:
            for _ in range(n):
                inner(1, 2.0, c=3.0)

        probe.wrap("outer", outer)()
        self.cost_in_ns = probe.own_ns["inner"] / n
        self.cost_out_ns = probe.own_ns["outer"] / n

    def net_ns(self) -> dict[str, float]:
        """Own time [ns] per component net of the timing's cost."""
        return {label: self.own_ns[label] - self.calls[label] * self.cost_in_ns
                - self.inner_calls[label] * self.cost_out_ns for label in self.own_ns}


@contextmanager
def timed_entry_points(timer: EntryTimer) -> Iterator[None]:
    """ENTRY_POINTS wrapped by ``timer`` (those the code has), restored after."""
    saved = []
    for label, spec in ENTRY_POINTS:
        module, _, names = spec.partition(":")
        for name in names.split():
            cls_name, _, attr = name.partition(".")
            cls = getattr(importlib.import_module(module), cls_name)
            original = cls.__dict__.get(attr)
            if original is None:
                continue
            saved.append((cls, attr, original))
            if isinstance(original, property):
                setattr(cls, attr, property(timer.wrap(label, original.fget)))
            else:
                setattr(cls, attr, timer.wrap(label, original))
    try:
        yield
    finally:
        for cls, attr, original in saved:
            setattr(cls, attr, original)


def entry_point_profile(cfg: dict, scen: scenario.Scenario) -> dict[str, tuple[float, float]]:
    """(net own time [s], calls) per ENTRY_POINTS component of one run."""
    timer = EntryTimer()
    timer.calibrate()
    with timed_entry_points(timer):
        simulate(cfg, scen)
    return {label: (ns / 1e9, timer.calls[label]) for label, ns in timer.net_ns().items()}


def print_entry_profile(costs: dict[str, tuple[float, float]], us_per_tick: float,
                        ticks: int) -> None:
    """The entry-point table, largest first: µs per tick, share of the unprofiled µs per tick,
    calls per tick; REST is that time minus the components'."""
    rows = {name: (s / ticks * 1e6, c / ticks) for name, (s, c) in costs.items()}
    rows[REST] = (us_per_tick - sum(us for us, _ in rows.values()), 0.0)
    print(f"\n{'component (timed calls)':<46}{'µs/tick':>9}{'share':>8}{'calls/tick':>12}")
    for name, (us, calls) in sorted(rows.items(), key=lambda kv: -kv[1][0]):
        print(f"{name:<46}{us:>9.1f}{us / us_per_tick * 100:>7.1f}%{calls:>12.1f}")
    print(f"{'total (unprofiled)':<46}{us_per_tick:>9.1f}{100.0:>7.1f}%")


MODES = {"compiled": "0", "pure": "1"}  # mode -> protocol.compiled.PURE_ENV's value


def load_case(args: argparse.Namespace) -> tuple[dict, scenario.Scenario]:
    """The configuration (hil.toml, the scenario's [config], --set) and the scenario to run."""
    scen = scenario.load(args.scenario)
    cfg = scen.config(config.load(REPO / "hil.toml"))
    for item in args.set:  # --set wins over the scenario's [config], as in hil sim
        config.apply_override(cfg, item)
    config.validate(cfg, "--set")
    return cfg, scen


def child_run(args: argparse.Namespace, mode: str) -> dict[str, Any]:
    """One warmed-up run in a new process with the modules of ``mode``: its figures."""
    command = [sys.executable, __file__, args.scenario, "--child", "run",
               *(f"--set={item}" for item in args.set)]
    env = {**os.environ, compiled.PURE_ENV: MODES[mode]}
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def print_speed(figures: dict[str, list[dict[str, Any]]]) -> None:
    """Real-time factors per mode (median, min, max) and the compiled/pure ratio."""
    print(f"{'real-time factor':<28}{'median':>8}{'min':>8}{'max':>8}")
    medians = {}
    for mode, runs in figures.items():
        for kind in ("loop", "cell"):
            values = [run[kind] for run in runs]
            medians[mode, kind] = statistics.median(values)
            print(f"{kind + ', ' + mode:<28}{medians[mode, kind]:>8.1f}"
                  f"{min(values):>8.1f}{max(values):>8.1f}")
    if len(figures) == 2:
        print(f"{'ratio compiled/pure, cell':<28}"
              f"{medians['compiled', 'cell'] / medians['pure', 'cell']:>8.2f}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="paper-nominal")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per mode (default 5)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="configuration override, as for hil sim")
    ap.add_argument("--blas-threads", action="store_true",
                    help="keep the BLAS's threads (default: one thread, as a sweep's worker)")
    ap.add_argument("--no-profile", action="store_true", help="real-time factors only")
    ap.add_argument("--child", choices=("run", "profile"), help=argparse.SUPPRESS)
    ap.add_argument("--us-per-tick", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not args.blas_threads and any(os.environ.get(k) != v for k, v in ONE_THREAD.items()):
        # the BLAS reads its thread count when it loads: start again with it set
        again = sys.argv[1:] if argv is None else list(argv)
        os.execve(sys.executable, [sys.executable, __file__, *again],
                  {**os.environ, **ONE_THREAD})
    cfg, scen = load_case(args)
    ticks = round(scen.duration_s / TS_S)
    if args.child == "run":
        simulate(cfg, scen)  # warm-up: imports, caches
        loop, cell = run_once(cfg, scen)
        print(json.dumps({"loop": loop, "cell": cell, "mode": compiled.install()}))
        return 0
    if args.child == "profile":
        print_profile(profile(cfg, scen), args.us_per_tick, ticks)
        print_entry_profile(entry_point_profile(cfg, scen), args.us_per_tick, ticks)
        return 0
    print(f"{args.scenario}: {scen.duration_s:g} s simulated, {ticks} ticks, {args.runs} runs "
          "per mode, alternating (each a new process, warmed up)")
    figures: dict[str, list[dict[str, Any]]] = {mode: [] for mode in MODES}
    for _ in range(args.runs):
        for mode in MODES:
            figures[mode].append(child_run(args, mode))
    print_speed(figures)
    if figures["compiled"][0]["mode"] != "compiled":
        print("(no compiled build matches the source: python -m protocol.compiled)")
    if not args.no_profile:
        pure_cell = statistics.median(run["cell"] for run in figures["pure"])
        us_per_tick = scen.duration_s / pure_cell / ticks * 1e6
        print(f"\nwhere a tick's time goes, in the pure-Python modules (compiled code is not "
              f"visible to the profiler): {us_per_tick:.1f} µs per tick")
        sys.stdout.flush()
        subprocess.run([sys.executable, __file__, args.scenario, "--child", "profile",
                        f"--us-per-tick={us_per_tick}", *(f"--set={item}" for item in args.set)],
                       env={**os.environ, compiled.PURE_ENV: "1"}, check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
