"""Spread of each SIL scenario's summary metrics over noise and link seeds.

``python benchmarks/sil_spread.py [--seeds 5] [SCENARIO ...]`` simulates each scenario once per
seed pair (``gauge.seed`` = s, ``link.seed`` = 100 + s) and prints, per metric, the bundled
configuration's value, the min, median and max over the seeds and the largest distance from
the bundled value: what a test bound on that metric must allow besides the bits of one host
(tests/rig/runs/test_sil_scenarios.py takes its tolerances from these figures).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import protocol  # noqa: E402,F401 - pins the numerics before numpy loads
from rig import config, scenario  # noqa: E402
from rig.runs.evaluate import evaluate_sil  # noqa: E402
from rig.runs.sil import simulate  # noqa: E402

SCENARIOS = ("paper-nominal", "payload-change", "delay-jump", "gauge-drift", "paper-tuning",
             "link-loss")


def summary(name: str, seed: int | None) -> dict[str, float | None]:
    """The summary figures of ``name`` with the seed pair of ``seed`` (None: as bundled)."""
    scen = scenario.load(name)
    overrides = {} if seed is None else {"gauge.seed": seed, "link.seed": 100 + seed}
    result = simulate(scen.config(config.load(), overrides), scen)
    return {k: v for k, v in evaluate_sil(result, scen)["summary"].items()
            if not k.startswith(("sim.", "timing."))}


def spread(name: str, seeds: int) -> None:
    base = summary(name, None)
    runs = [summary(name, s) for s in range(1, seeds + 1)]
    print(f"\n{name} ({seeds} seeds)")
    print(f"{'metric':40} {'bundled':>10} {'min':>10} {'median':>10} {'max':>10} {'|d|max':>10}")
    for metric, value in sorted(base.items()):
        values = [r.get(metric) for r in runs]
        numbers = sorted(float(v) for v in values if isinstance(v, int | float)
                         and math.isfinite(float(v)))
        if not isinstance(value, int | float) or not numbers:
            print(f"{metric:40} {value!s:>10}")
            continue
        far = max(abs(v - float(value)) for v in numbers)
        print(f"{metric:40} {value:10.4g} {numbers[0]:10.4g} {numbers[len(numbers) // 2]:10.4g}"
              f" {numbers[-1]:10.4g} {far:10.4g}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    for name in args.scenarios:
        spread(name, args.seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
