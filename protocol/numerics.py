"""The same numerics on every x86-64 host with AVX2 and FMA: the BLAS kernels and numpy's SIMD
paths are pinned before numpy loads.

Why: OpenBLAS (numpy's and scipy's) picks its kernels for the CPU when it loads, and numpy
dispatches its vectorised loops (exp, log, sin, ...) to the widest SIMD the CPU has. Other
kernels round otherwise in the last digit, and the controller's event chain can turn one such
digit into a lock 34 ms earlier: a simulation, a sweep cell or a replay would differ by host.
:func:`pin` (run by the ``protocol`` package, so before any flexhil module imports numpy) sets
for the process and its children what every such CPU runs alike: OpenBLAS's Haswell kernels on
one thread and numpy without its AVX-512 loops. glibc's libm takes its FMA variants on all of
them, and the compiled modules are built without ``-march``.

Where it cannot pin (another architecture, a CPU without AVX2 or FMA, numpy loaded before
flexhil), the host's own choice stands and :func:`state` says why (``version.json`` records it).
``FLEXHIL_NUMERICS=host`` leaves the choice to the host on purpose (to measure what the pin
removes).
"""

from __future__ import annotations

import os
import platform
import sys

MODE_ENV = "FLEXHIL_NUMERICS"  # "host": do not pin
ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                     "MKL_NUM_THREADS")}
"""Numerics on one thread in every hil process and sweep worker, on any host (rig.cli sets it):
the matrices are small, a BLAS's own threads spin on the cores the rig's other processes (or
workers) need, and one thread is part of the pin below."""
PINNED = {
    "OPENBLAS_CORETYPE": "Haswell",  # AVX2+FMA kernels; Zen's are the same code
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX "
                                "AVX512_CLX AVX512_CNL AVX512_FP16 AVX512_KNL AVX512_KNM",
    **ONE_THREAD,
}
"""The environment that pins them (numpy ignores feature names it does not know)."""
NEEDS = ("avx2", "fma")  # the CPU flags the pinned kernels need

_state: dict[str, str] = {}


def pin() -> str:
    """Pin the numerics for this process and its children if it can; returns :func:`state`.
    Idempotent: the first call decides."""
    if "state" not in _state:
        _state["state"] = _pin()
    return _state["state"]


def state() -> str:
    """"pinned (...)" or "host (why not pinned)": what decides this process's numerics."""
    return pin()


def _pin() -> str:
    if os.environ.get(MODE_ENV, "") == "host":
        return f"host ({MODE_ENV}=host)"
    if platform.machine() not in ("x86_64", "AMD64"):
        return f"host (not pinned on {platform.machine()}: results may differ by CPU)"
    missing = [flag for flag in NEEDS if flag not in _cpu_flags()]
    if missing:
        return f"host (the CPU lacks {'/'.join(missing)}: results may differ by CPU)"
    already = all(os.environ.get(name) == value for name, value in PINNED.items())
    if "numpy" in sys.modules and not already:
        return "host (numpy was loaded before flexhil: import flexhil's packages first)"
    overridden = [f"{name}={os.environ[name]}" for name in PINNED
                  if os.environ.get(name, PINNED[name]) != PINNED[name]]
    os.environ.update(PINNED)
    told = f"; the environment's {', '.join(overridden)} overridden" if overridden else ""
    return f"pinned (OpenBLAS {PINNED['OPENBLAS_CORETYPE']}, 1 thread, numpy without AVX-512{told})"


def _cpu_flags() -> set[str]:
    """The CPU's feature flags (Linux's /proc/cpuinfo; empty where it cannot be read)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def in_force() -> dict[str, str]:
    """What runs now (for version.json): the pin's state and each BLAS library's kernel and
    threads as loaded (threadpoolctl; loads numpy)."""
    out = {"state": state()}
    try:
        import numpy  # noqa: F401 - its BLAS must be loaded to be seen
        from threadpoolctl import threadpool_info
    except ImportError:
        return out
    for info in threadpool_info():
        if info.get("user_api") == "blas":
            name = os.path.basename(str(info.get("filepath", info.get("prefix", "blas"))))
            out[name] = f"{info.get('architecture')} ({info.get('num_threads')} threads)"
    return out
