"""``hil`` with a metric that raises, for the tests of a run cut short by an exception
(rig.runs.guard): rig.runs.metrics.compute divides by zero for a run whose delay prior
``smith.tau0_s`` is 0.5 s or more (the default is 0.5), as a metric with a bug for some
configurations would, and computes as usual otherwise.

Run as the ``hil`` command: ``python broken_metric.py sim SCENARIO ...``. A sweep's local pool
processes are spawned and run this script as their main module (``__mp_main__``), so its cells'
metrics raise the same way. Imported (for ``BUG``), it changes nothing.
"""

from __future__ import annotations

import sys
from typing import Any

from rig.runs import metrics

BUG = "a metric divided by zero"
_compute = metrics.compute


def compute(trace: Any, locks: Any, events: Any, scenario: Any, cfg: dict[str, Any],
            *rest: Any) -> dict[str, Any]:
    if cfg["smith"]["tau0_s"] >= 0.5:
        raise ZeroDivisionError(BUG)
    return _compute(trace, locks, events, scenario, cfg, *rest)


# the command, or a sweep's pool process (imported by a test, the metric is left as it is)
if __name__ in ("__main__", "__mp_main__"):
    metrics.compute = compute

if __name__ == "__main__":
    from rig.cli.main import main

    sys.exit(main())
