"""The set point's reference model while the pre-lock tuning is in force (docs/prelock.md).

The pre-lock tuning buys robustness to the priors' errors with a larger phase margin, and its
set-point response overshoots (about 20 % with an exact model). Its set point need not go through
that feedback: the reference model closes the performance tuning R_ref = Kd_ref·D^α_ref around the
predictor's model G* alone,

    u_m = r − Kd_ref·D^α_ref[y_m],   y_m = G*·u_m,

the predictor feeds u_m forward and closes the robust feedback on the deviation from it,
u = u_m − Kd·D^α[ŷ − y_m] (two degrees of freedom). With an exact model ŷ = y_m, so the set point is
followed as the performance tuning follows it; the loop's stability is the robust feedback's,
whatever u_m is. Units: angles [rad], Ts [s].
"""

from __future__ import annotations

from typing import Any

from controller.fractional import FractionalDerivative, FractionalSettings
from controller.model import ModelParams, ZohModel


class ReferenceModel(ZohModel):
    """u_m and y_m per tick: G* (the predictor's ZOH model, :func:`controller.smith.model_zoh`)
    in closed loop with Kd_ref·D^α_ref."""

    __slots__ = ("kd", "dalpha", "u")

    def __init__(self, ad: tuple[float, ...], state: tuple[float, float, float, float],
                 dalpha: FractionalDerivative, kd: float) -> None:
        """``ad``: the model's [Ad | Bd] entries; ``state``: its start [θm, θ̇m, θt, θ̇t] (the
        predictor's model state now); ``dalpha``, ``kd``: D^α_ref (its memory set) and Kd_ref."""
        self._ad = ad
        self._x0, self._x1, self._x2, self._x3 = state
        self.dalpha = dalpha
        self.kd = kd
        self.u = state[0]

    @property
    def y_m(self) -> float:
        """The model's tip angle θt this sample [rad]."""
        return self._x2

    def set_model(self, ad: tuple[float, ...], kd: float) -> None:
        """A retune of the model and Kd_ref, bumplessly: the state is kept, and the jump of
        D^α_ref's input goes into its memory."""
        self.dalpha.shift_memory((kd - self.kd) * self._x2)
        self._ad, self.kd = ad, kd

    def output_now(self, r_rad: float) -> float:
        """u_m this sample would have (no state change) [rad]."""
        return r_rad - self.dalpha.peek(self.kd * self._x2)

    def step(self, r_rad: float) -> float:
        """One tick: set point r [rad] -> u_m [rad]; the model advances with it."""
        u = r_rad - self.dalpha.update(self.kd * self._x2)
        self.u = u
        self._advance(u)
        return u

    def coast(self) -> None:
        """A tick without sensors: the model goes on with the held u_m."""
        self._advance(self.u)


def reference_model(p: ModelParams, ad: tuple[float, ...], state: tuple[float, float, float, float],
                    ts_s: float, fractional: FractionalSettings, y0_history: Any = None
                    ) -> ReferenceModel | None:
    """The reference model p asks for (None if none): from the predictor's model (``ad``,
    ``state``), D^α_ref (Ts [s], band limits) run over the history of its y0 [rad] (None: at rest
    at θt now)."""
    if p.reference is None:
        return None
    alpha, kd = p.reference
    dalpha = FractionalDerivative.from_settings(alpha, ts_s, fractional)
    if y0_history is None:
        dalpha.reset_to(kd * state[2])
    else:
        dalpha.replay(kd * y0_history)
    return ReferenceModel(ad, state, dalpha, kd)
