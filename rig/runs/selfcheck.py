"""The compiled modules' self-check case (protocol.compiled.verify runs it twice, compiled and
pure, and compares): ``python -m rig.runs.selfcheck OUT.npz`` simulates the bundled check
scenario (rig/defaults/checks/compiled.toml) and saves every trace column, the lock and event
logs (as JSON text) and the module mode in force. Whatever raises goes to stderr as a traceback
and the exit status is 1."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from rig.defaults import CONFIG, FOLDER

CASE = FOLDER / "checks" / "compiled.toml"


def run_case(out: str) -> None:
    """Simulate the check scenario and save what it produced to ``out`` (.npz)."""
    import numpy as np

    from protocol import compiled
    from rig import config, scenario
    from rig.runs.sil import simulate

    scen = scenario.load(str(CASE))
    result = simulate(scen.config(config.load(CONFIG)), scen)
    logs = json.dumps({"locks": result.locks, "events": result.events}, default=repr)
    np.savez(out, _mode=np.array(compiled.install()), _logs=np.array(logs), **result.trace)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print("usage: python -m rig.runs.selfcheck OUT.npz", file=sys.stderr)
        return 2
    run_case(args[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
