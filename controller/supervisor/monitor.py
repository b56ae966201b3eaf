"""Delay monitor of the adaptive supervisor: a delay change at rest found from the stored samples,
before the mistuned loop rings (MATH.md §9.5).

At rest a jump of the link delay leaves the model in use wrong while nothing moves: the loop,
now mistuned, rings up slowly from its rest jitter, and the prediction error's rms reaches
``supervisor.error_threshold_rad`` one to three seconds later. Yet the loop's own set-point
jitter (gauge noise through D^α) keeps exciting θm* → θm, so the stored samples already say which
delay the link has. While the model in use is trusted at rest and the prediction error is above
``supervisor.monitor_rms_rad`` (well above the rest floor, well below the threshold) at some
time of a ``supervisor.monitor_every_s``, the monitor checks the delay in use at its end on the last
``supervisor.monitor_window_s`` of samples (:meth:`controller.estimator_delay.fit.OeProblem.check`,
a grid without refinement). A check whose best delay fits (relative residual within
``error_fit_max_rel_residual``), is unambiguous (contrast ``error_fit_min_contrast``) and explains
θm ``error_fit_reference_ratio`` times better than the delay in use, and a second such check
right after it that finds the same delay, make an error trigger.
Checks are fit jobs like the τ channel's (:mod:`controller.fitting`), tagged so that the
supervisor routes their results here; results of a watch that has since ended are dropped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import numpy as np

from controller.estimator_delay.fit import SEPARATION_S, DelayCheck, OeProblem
from controller.supervisor.settings import SupervisorSettings

MONITOR = "delay-monitor"  # the tag of a check's result (τ fits return (generation, outcome))


def _check_job(gen: int, u: np.ndarray, y: np.ndarray, score_from: int, mu: float, ts: float,
               tau_max: float, allowance: float, tau_ref: float) -> tuple[str, int, DelayCheck]:
    """A check, tagged with the monitor and its watch generation (it pickles: any process)."""
    problem = OeProblem(u, y, score_from, None, mu, ts, tau_max, math.inf, allowance, False, None)
    return MONITOR, gen, problem.check(tau_ref)


def is_check(result: Any) -> bool:
    """A fit job's result comes from the monitor."""
    return isinstance(result, tuple) and len(result) == 3 and result[0] == MONITOR


class DelayMonitor:
    """Checks of the delay in use at rest (see the module docstring); ``checks`` counts them."""

    __slots__ = ("enabled", "wants_fit", "checks", "last", "_rms", "_every", "_window", "_ts",
                 "_tau_max", "_allowance", "_max_rel", "_contrast", "_ratio", "_count", "_gen",
                 "_suspect", "_found")

    def __init__(self, settings: SupervisorSettings) -> None:
        """hil.toml [supervisor] monitor_* and error_fit_* keys; off when ``monitor_rms_rad`` is 0,
        without adaptation or error restarts, or with a delay estimator that needs rest."""
        ident, pol = settings.identify, settings.policy
        self._ts = ident.ts_s
        self._tau_max = ident.tau_max_s
        self._rms = pol.monitor_rms_rad
        self._every = max(1, round(pol.monitor_every_s / ident.ts_s))
        self._window = self.window_ticks(settings)
        self._allowance = (ident.encoder_lsb_rad**2 / 12.0) * self._window
        self._max_rel = pol.error_fit_max_rel_residual
        self._contrast = pol.error_fit_min_contrast
        self._ratio = pol.error_fit_reference_ratio
        self.enabled = (pol.monitor_rms_rad > 0.0 and settings.adaptive and pol.restart_on_error
                        and ident.delay_method == "exact")
        self.wants_fit = False
        self.checks = 0
        self.last: DelayCheck | None = None
        self._count = 0
        self._gen = 0
        self._suspect = False
        self._found = math.nan  # the changed delay the last check found [s] (nan: none)

    @staticmethod
    def window_ticks(settings: SupervisorSettings) -> int:
        """The scored window of a check [ticks] (the input history keeps τ_max more)."""
        return round(settings.policy.monitor_window_s / settings.identify.ts_s)

    def update(self, trusted_at_rest: bool, error_rms_rad: float) -> None:
        """Per tick: watch while the model in use is trusted at rest (the error detector armed,
        r at rest); a check is due at the end of each ``monitor_every_s`` of watching in which
        the prediction error's rms [rad] went above ``monitor_rms_rad`` (``wants_fit``)."""
        if not (self.enabled and trusted_at_rest):
            if self._count:
                self._count = 0
                self._suspect = self.wants_fit = False
                self._found = math.nan
                self._gen += 1
            return
        self._count += 1
        if error_rms_rad > self._rms:
            self._suspect = True
        if self._count % self._every == 0:
            self.wants_fit = self.wants_fit or self._suspect
            self._suspect = False

    def take_job(self, ref: Sequence[float], meas: Sequence[float],
                 model: tuple[float, float]) -> Callable[[], Any] | None:
        """The due check on the stored samples (θm* [rad], θm [rad], oldest first) against
        ``model`` = (τ*, μ*) [s] in use, as a picklable job; None without enough samples."""
        self.wants_fit = False
        score_from = len(ref) - self._window
        if score_from < 1:
            return None
        u = np.array(ref, dtype=float)
        u -= u[0]
        return partial(_check_job, self._gen, u, np.array(meas, dtype=float), score_from,
                       model[1], self._ts, self._tau_max, self._allowance, model[0])

    def changed(self, result: tuple[str, int, DelayCheck]) -> bool:
        """Install a check's result: True when it and the check before it in the same watch
        say the delay changed, to the same delay (within SEPARATION_S): at rest the motor's
        stick-slip leaves even the right delay a poor fit, and one check in a few hundred finds
        some other delay nearly good enough by chance, never the same one twice."""
        _, gen, check = result
        if gen != self._gen:
            return False
        self.checks += 1
        self.last = check
        if not (check.rel <= self._max_rel and check.contrast >= self._contrast
                and not check.reference_rel < self._ratio * check.rel):
            self._found = math.nan
            return False
        again = abs(check.tau_s - self._found) <= SEPARATION_S
        self._found = check.tau_s
        return again
