"""Regenerate the reference SIL metrics the scenario tests compare with, within tolerances
(``python -m tests.rig.runs.golden``).

Only after a change meant to change the SIL's behaviour (say which in the commit message)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.rig.runs.test_sil_scenarios import GOLDEN, SIL_SCENARIOS, stable

if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        for name in SIL_SCENARIOS:
            subprocess.run([sys.executable, "-m", "rig.cli.main", "sim", name, "--runs", tmp],
                           check=False, capture_output=True)
            folder = next(Path(tmp).glob(f"{name}-sil-*"))
            body = stable(json.loads((folder / "metrics.json").read_text()))
            (GOLDEN / f"{name}.json").write_text(json.dumps(body, indent=1, sort_keys=True))
            print(name, "written")
