"""The same SIL on every x86-64 host (protocol.numerics): a scenario's trace, locks and events
come out bit for bit the same twice on one host and under every OpenBLAS kernel and numpy
dispatch setting a host could bring, and without the pin the kernels do differ (so the
comparison can fail)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from protocol import numerics
from tests.conftest import REPO

RUN = """\
import hashlib, json, sys
from protocol import numerics
from rig import config, scenario
from rig.runs.sil import simulate
scen = scenario.load(sys.argv[1])
result = simulate(scen.config(config.load()), scen)
digest = hashlib.sha256()
for name in sorted(result.trace):
    digest.update(name.encode() + result.trace[name].tobytes())
digest.update(json.dumps([result.locks, result.events], default=repr).encode())
print(json.dumps({"digest": digest.hexdigest(), "numerics": numerics.in_force(),
                  "locks": [[lock["kind"], lock["tick"], repr(lock["value"])]
                            for lock in result.locks]}))
"""
KERNELS = ("Haswell", "SkylakeX", "Zen", "Nehalem", "Prescott")
"""The OpenBLAS kernels of the CPUs CI and the benches have had (a host picks its own)."""
DISPATCH = ("X86_V3", "X86_V4 AVX512_ICL AVX512_SPR")
"""numpy SIMD settings besides the one found: without AVX2, without AVX-512."""
UNPINNED_ORDER = ("Haswell", "Prescott", "Nehalem", "Zen", "SkylakeX")
"""The kernels unpinned, the most unlike first (SSE3 against AVX2), so that the first pair
usually differs already."""
PINNABLE = numerics.state().startswith("pinned") or os.environ.get(numerics.MODE_ENV) == "host"
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600),
              pytest.mark.skipif(not PINNABLE, reason=f"not pinnable here: {numerics.state()}")]


def _sil(name: str, **env: str) -> dict:
    import json

    clean = {k: v for k, v in os.environ.items()
             if k not in (*numerics.PINNED, numerics.MODE_ENV)}
    done = subprocess.run([sys.executable, "-c", RUN, name], cwd=REPO, capture_output=True,
                          text=True, timeout=300, env={**clean, **env})
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_every_kernel_and_dispatch_gives_the_same_bits() -> None:
    """delay-jump: three locks and a relock, the event chain that turned a 15th-digit change
    into a lock 34 ms earlier."""
    name = "delay-jump"
    runs = {f"OPENBLAS_CORETYPE={kernel}": _sil(name, OPENBLAS_CORETYPE=kernel)
            for kernel in KERNELS}
    runs.update({f"NPY_DISABLE_CPU_FEATURES={features}": _sil(
        name, NPY_DISABLE_CPU_FEATURES=features) for features in DISPATCH})
    runs["again"] = _sil(name)
    first = runs["again"]
    assert first["numerics"]["state"].startswith("pinned"), first["numerics"]
    for label, run in runs.items():
        assert run["digest"] == first["digest"], (label, run["locks"], first["locks"])
        assert all(v.startswith("Haswell (1 ") for k, v in run["numerics"].items()
                   if k != "state"), (label, run["numerics"])


def _runnable(kernel: str) -> bool:
    """Whether this CPU can run ``kernel`` unpinned (SkylakeX needs AVX-512)."""
    return kernel != "SkylakeX" or "avx512f" in numerics._cpu_flags()


def test_without_the_pin_the_kernels_differ() -> None:
    """What the pin removes: the host's choice of kernel changes the bits (the comparison above
    is not one that cannot fail)."""
    digests: dict[str, str] = {}
    for kernel in sorted(filter(_runnable, KERNELS), key=UNPINNED_ORDER.index):
        digests[kernel] = _sil("delay-jump", OPENBLAS_CORETYPE=kernel,
                               **{numerics.MODE_ENV: "host"})["digest"]
        if len(set(digests.values())) > 1:
            break  # one difference shows it
    print(digests)
    assert len(set(digests.values())) > 1, digests
