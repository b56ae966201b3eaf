"""Benchmark of what the identification costs per call: one estimator-2 update (MATH §4) and one
exact-delay fit (MATH §3), on the reference traces of ``../shared/data`` (MATH §8).

Run: ``.venv/bin/python benchmarks/estimator_costs.py [--repeats N] [--quick]`` (a benchmark, not
a test; prints figures, no pass/fail). These are the costs tests/controller once bounded on the
wall clock (an update under 20 us, a fit under 0.5 s), which a shared host's stalls of 10-600 ms
make a matter of luck in a test; the tests keep what the estimators compute, this prints what
they cost.

* estimator-2 update: ``FrequencyEstimator.update`` from the motor onset to the end of each
  reference trace, every call timed on its own (``time.perf_counter_ns``; the timer's own cost,
  measured on empty calls just before, is printed beside it, not taken off), and the mean of
  each batch of BATCH consecutive calls (the figure the test once bounded: its best batch).
* exact-delay fit: every fit ``controller.identify.identify`` makes on each reference trace,
  with the settings tests/controller/test_identify.py uses (hil.toml and SETTINGS), as it
  records them itself (``fit_cost_s``).

Each is given as median / p99 / max over all the calls of ``--repeats`` passes, against the 2 ms
tick (TS_S) and the bound the test once set.
"""

from __future__ import annotations

import argparse
import csv
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller.estimator_frequency import FrequencyEstimator
from controller.identify import IdentifySettings, identify, motion_onset
from protocol import compiled
from protocol.timing import TS_S
from rig import config

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
TRACES = ("nominal-noisefree", "nominal-noise1pct")
SETTINGS = {"onset_threshold_lsb": 3.5, "frequency_start": "onset", "input_hold": "foh"}
BATCH = 300  # consecutive updates per batch mean
UPDATE_BOUND_S, FIT_BOUND_S = 20e-6, 0.5  # the bounds the tests once asserted


def load(name: str) -> list[np.ndarray]:
    """(t [s], θm* [rad], θm [rad], Γ̂ [N·m]) of a reference trace."""
    with (DATA / f"{name}.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return [np.array([float(r[c]) for r in rows]) for c in ("t", "theta_ref", "theta_m", "gauge")]


def update_costs(settings: IdentifySettings, traces: list[list[np.ndarray]]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(each update's duration [s], each batch's mean [s]) of estimator 2 from the onset."""
    each: list[int] = []
    batches: list[float] = []
    for _t, _ref, theta_m, gauge in traces:
        onset = motion_onset(theta_m, settings.onset_threshold_rad) or 0
        th, ga = theta_m[onset:].tolist(), gauge[onset:].tolist()
        est = FrequencyEstimator(settings.ts_s, settings.cond_max)
        for first in range(0, len(th) - BATCH + 1, BATCH):
            start = time.perf_counter_ns()
            for i in range(first, first + BATCH):
                t0 = time.perf_counter_ns()
                est.update(th[i], ga[i])
                each.append(time.perf_counter_ns() - t0)
            batches.append((time.perf_counter_ns() - start) * 1e-9 / BATCH)
    return np.array(each) * 1e-9, np.array(batches)


def timer_cost_s(calls: int = 10000) -> float:
    """Median cost [s] of one timed empty call, as update_costs times each update."""
    out = []
    for _ in range(calls):
        t0 = time.perf_counter_ns()
        out.append(time.perf_counter_ns() - t0)
    return float(np.median(out)) * 1e-9


def fit_costs(settings: IdentifySettings, traces: list[list[np.ndarray]]) -> np.ndarray:
    """Every exact-delay fit's duration [s] in ``identify`` of each trace."""
    return np.array([c for data in traces for c in identify(*data, settings)["fit_cost_s"]])


def figures(values_s: np.ndarray, unit: str) -> str:
    """'median a, p99 b, max c UNIT over n' of durations [s] (unit "us" or "ms")."""
    scale = {"us": 1e6, "ms": 1e3}[unit]
    median, p99, top = (float(v) * scale for v in np.percentile(values_s, (50, 99, 100)))
    return f"median {median:.2f}, p99 {p99:.2f}, max {top:.2f} {unit} over {len(values_s)}"


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="passes over the traces (default 5)")
    ap.add_argument("--quick", action="store_true", help="one pass over one trace (smoke run)")
    args = ap.parse_args(argv)
    names = TRACES[:1] if args.quick else TRACES
    repeats = 1 if args.quick else max(1, args.repeats)
    settings = IdentifySettings.from_config(config.load(ROOT / "hil.toml"), **SETTINGS)
    traces = [load(name) for name in names]
    each, batches, fits = [], [], []
    for _ in range(repeats):
        e, b = update_costs(settings, traces)
        each.append(e)
        batches.append(b)
        fits.append(fit_costs(settings, traces))
    print(f"flexhil estimator costs: {repeats} pass(es) over {', '.join(names)}; "
          f"tick {TS_S * 1e3:g} ms; per-tick modules {compiled.install()}")
    print(f"estimator-2 update, each call:  {figures(np.concatenate(each), 'us')} calls "
          f"(timer alone {timer_cost_s() * 1e6:.2f} us)")
    best = float(np.min(np.concatenate(batches)))
    print(f"estimator-2 update, batch mean: {figures(np.concatenate(batches), 'us')} batches "
          f"of {BATCH}; best {best * 1e6:.2f} us (the test's bound was "
          f"{UPDATE_BOUND_S * 1e6:g} us)")
    print(f"exact-delay fit:                {figures(np.concatenate(fits), 'ms')} fits "
          f"(the test's bound was {FIT_BOUND_S * 1e3:g} ms per fit)")


if __name__ == "__main__":
    main()
