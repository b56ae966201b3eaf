"""The supervisor's modes (MATH.md §9.5): trust in the model in use, and the state of each
identification channel. Each replaces overlapping flags; :class:`Supervisor` derives
``identifying`` (ω pending or τ running), ``safe`` and ``provisional`` from them.
"""

from __future__ import annotations

from enum import Enum


class Trust(Enum):
    """Trust in the model the predictor uses; Kd follows it (:meth:`Supervisor._retune`)."""

    NORMAL = "normal"  # the tuning's Kd: the pre-lock one until identified, then performance
    SAFE = "safe"  # error trigger at rest, most likely a wrong τ*: performance Kd × error_kd_factor
    PROVISIONAL = "provisional"  # in safe mode, τ* from stored samples: × provisional factor


class OmegaState(Enum):
    """The ω channel: estimator 2 and its sentinel (MATH.md §4, §5)."""

    IDLE = "idle"  # locked, timed out, or never started
    WAITING = "waiting"  # restarted, started at motion onset (estimator.frequency_start)
    RUNNING = "running"  # fed every tick


class TauState(Enum):
    """The τ channel: delay estimator and its sentinels (MATH.md §3, §5, §9.5)."""

    IDLE = "idle"  # locked, timed out, or never started
    FROM_REST = "from_rest"  # started at a maneuver from the rest before it
    FROM_HISTORY = "from_history"  # started from the stored samples (error trigger, safe mode)


IDENTIFIED = frozenset({"omega", "tau"})  # the locks that identify the model


class ModelTrust:
    """Safe mode (MATH.md §9.5) as a state machine over :class:`Trust`, and whether the model is
    identified (the pre-lock tuning's end, docs/prelock.md).

    NORMAL → SAFE at an error trigger while r is at rest: the loop excites itself, most likely a
    wrong τ* (a delay jump; a τ* error of 0.1 s destabilises the loop at rest). SAFE → PROVISIONAL
    while a provisional τ* from stored samples is in use. Back to NORMAL at the τ lock, or at the ω
    lock after it if ŵ has not locked since the trigger (a payload change also triggers it).
    Identified: ω and τ have both locked (retunes applied) since the start or the last error
    trigger; until then the model is the priors' or in doubt.
    """

    __slots__ = ("mode", "_omega_trusted", "_locked")

    def __init__(self) -> None:
        self.mode = Trust.NORMAL
        self._omega_trusted = True  # ŵ locked since the last error trigger (or none yet)
        self._locked: set[str] = set()  # "omega", "tau" applied since the start or the trigger

    @property
    def identified(self) -> bool:
        """ω and τ locked since the start or the last error trigger."""
        return len(self._locked) == len(IDENTIFIED)

    def identified_with(self, kind: str) -> bool:
        """Identified once the lock of ``kind`` ("omega" | "tau") is applied too."""
        return self._locked | {kind} >= IDENTIFIED

    def applied(self, kind: str) -> None:
        """The lock of ``kind`` ("omega" | "tau") was applied to the predictor."""
        self._locked.add(kind)

    @property
    def safe(self) -> bool:
        """Safe mode, with a provisional τ* or not."""
        return self.mode is not Trust.NORMAL

    def error_trigger(self, at_rest: bool) -> None:
        """A prediction-error restart; ``at_rest``: r was at rest."""
        self._omega_trusted = False
        self._locked.clear()
        if at_rest:
            self.mode = Trust.SAFE

    def tau_lock(self) -> None:
        """τ locked: the model is trusted again if ŵ is."""
        if self._omega_trusted:
            self.mode = Trust.NORMAL

    def omega_lock(self, tau_locked: bool) -> None:
        """ω locked; ``tau_locked``: τ too since its restart (safe mode waited for ŵ)."""
        self._omega_trusted = True
        if tau_locked:
            self.mode = Trust.NORMAL
