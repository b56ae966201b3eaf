"""Bumpless retunes of the Smith predictor (MATH.md §7 note ii, docs/prelock.md): new parameters
are installed at the start of a sample with F re-run over the stored history of e, D^α's memory
made the one the new model's input history would have left, and what is left of a jump in θm*
decaying with ``transfer_s``. The base of :class:`controller.smith.SmithPredictor`, which builds
the state it works on (history rings, F and D^α, the reference model) and sets the model.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.filter_f import refiltered_state
from controller.fractional import FractionalDerivative, FractionalSettings
from controller.model import ModelParams, ZohModel
from controller.reference import ReferenceModel, reference_model


class BumplessRetune(ZohModel):
    """``_apply_retune`` and its history work, for the predictor that inherits it."""

    __slots__ = (
        "ts_s", "predictor", "fractional", "params", "_transfer_gain", "_transfer", "_d",
        "_inv_k", "_kd", "_fb", "_fs1", "_fs2", "_fs3", "_fs4", "_dalpha", "_pending", "_ref",
        "_y0h", "_th", "_gh", "_ymh", "_xh", "_i", "_n", "_ne",
    )
    ts_s: float
    predictor: str
    fractional: FractionalSettings
    params: ModelParams
    _transfer_gain: float  # per-sample decay of the transfer term (0: none)
    _transfer: float  # what is left of the last law change's jump in u − r [rad]
    _d: int  # τ* in samples
    _inv_k: float  # 1/k* [rad/(N·m)]
    _kd: float
    _fb: tuple[float, ...]  # F in direct form (controller.filter_f.direct_form)
    _fs1: float
    _fs2: float
    _fs3: float
    _fs4: float
    _dalpha: FractionalDerivative
    _pending: ModelParams | None
    _ref: ReferenceModel | None
    _y0h: list[float]  # history rings of y0, θm, the gauge, y_m and D^α's input, n long
    _th: list[float]
    _gh: list[float]
    _ymh: list[float]
    _xh: list[float]
    _i: int  # the ring's slot of this sample
    _n: int
    _ne: int  # history samples F is re-run over on a retune

    def _set_model(self, p: ModelParams) -> None:
        """Install p's model, delay and F (the predictor's)."""
        raise NotImplementedError

    def _input_now(self, theta_m_rad: float, gauge_nm: float) -> float:
        """D^α's input Kd·(ŷ − y_m) this sample would have with the installed parameters (no
        state change; y_m = 0 without a reference model)."""
        e = theta_m_rad - gauge_nm * self._inv_k - self._y0h[self._i - self._d]
        y_m = 0.0 if self._ref is None else self._ref.y_m
        return self._kd * (self._x2 + self._fb[0] * e + self._fs1 - y_m)

    def _law_now(self, x: float) -> float:
        """u − r this sample with D^α's input x (no state change) [rad]."""
        ref = self._ref
        return -self._dalpha.peek(x) - (0.0 if ref is None else ref.dalpha.peek(ref.kd * ref.y_m))

    def _apply_retune(self, p_new: ModelParams, theta_m_rad: float, gauge_nm: float) -> None:
        """Install the pending parameters ``p_new`` at the start of this sample bumplessly.
        D^α's memory is made the one the new model's input history would have left: with α and
        the reference model kept, the change of that history is replayed and added to it (the
        long memory from before stays); a new α or reference model gets a new D^α run over the
        history, and the jump left in u decays with ``transfer_s``. With ``transfer_s`` = 0 and
        the law kept, the jump of D^α's input goes into its memory (MATH.md §7 note ii)."""
        p_old, self._pending = self.params, None
        # the current y0 belongs to this sample's history slot for both evaluations
        self._y0h[self._i] = self._x2
        x_old = self._input_now(theta_m_rad, gauge_nm)
        new_law = p_new.alpha != p_old.alpha or p_new.reference != p_old.reference
        replay = new_law or self._transfer_gain > 0.0
        law_old = self._law_now(x_old) if new_law else 0.0
        old = self._dalpha
        if new_law:  # F's roll-off is designed with the D^α it will serve
            self._dalpha = FractionalDerivative.from_settings(p_new.alpha, self.ts_s,
                                                              self.fractional)
        self.params = p_new
        self._set_model(p_new)
        y_hat_history, y0_history = self._refilter_f()
        x_history = self._kd * (y_hat_history - self._reference_history(p_new, new_law,
                                                                         y0_history))
        if not replay:
            old.shift_memory(self._input_now(theta_m_rad, gauge_nm) - x_old)
            return
        settled = slice(len(x_history) // 2, None)  # after F's start over the history
        if new_law:
            self._dalpha.replay(x_history[settled])
        else:  # keeps the long memory from before the history: only the change is replayed
            x_old_history = np.asarray(self._xh)[self._history_index()]
            self._dalpha.add_response((x_history - x_old_history)[settled])
        if new_law and self._transfer_gain > 0.0:
            self._transfer += self._law_now(self._input_now(theta_m_rad, gauge_nm)) - law_old

    def _reference_history(self, p: ModelParams, new_law: bool, y0_history: np.ndarray) -> Any:
        """Install p's reference model (a new one as if it had tracked the model: y_m = y0 over
        the history) and return y_m over the history [rad] (0 without one)."""
        idx = self._history_index()
        if p.reference is None or self._ref is None or new_law:
            self._ref = reference_model(p, self._ad, self.state, self.ts_s, self.fractional,
                                        y0_history)
            if self._ref is None:
                return 0.0
            for j, y0 in zip(idx.tolist(), y0_history.tolist(), strict=True):
                self._ymh[j] = y0
            return y0_history
        self._ref.set_model(self._ad, p.reference[1])
        return np.asarray(self._ymh)[idx]

    def _history_index(self) -> np.ndarray:
        """Ring indices of the last n_e samples, oldest first."""
        return np.arange(self._i - self._ne, self._i) % self._n

    def _refilter_f(self) -> tuple[np.ndarray, np.ndarray]:
        """Re-run the new F over the last n_e samples of e, recomputed with the new d and k̂;
        returns ŷ and y0 over them [rad]."""
        n, d = self._n, self._d
        idx = self._history_index()
        th = np.asarray(self._th)[idx]
        gh = np.asarray(self._gh)[idx]
        y0_ring = np.asarray(self._y0h)
        y0 = y0_ring[idx]
        e = th - gh * self._inv_k - y0_ring[(idx - d) % n]
        if self.predictor != "filtered":
            return y0 + e, y0
        states, f = refiltered_state(self._fb, e)
        self._fs1, self._fs2, self._fs3, self._fs4 = states
        return y0 + f, y0
