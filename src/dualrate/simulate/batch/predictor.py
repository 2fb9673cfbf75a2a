"""The prediction stage (paper 3.18-3.23) for all runs at once: :class:`BatchPredictor`.

Examples
--------
>>> import numpy as np
>>> from dualrate.config import ControllerConfig, Timing
>>> from dualrate.plant import Plant
>>> cfg = ControllerConfig(Timing(T=0.1, N=2, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=3)
>>> model = Plant.from_tf([6.3], [1.0, 17.7, 0.0])
>>> pred = BatchPredictor(cfg, model, "di")
>>> u, y, x, held = pred.predict(np.zeros((2, 2)), np.ones(2), np.zeros(2), np.zeros(2),
...                              np.zeros(4), np.zeros(2))
>>> u.shape, x.shape
((2, 3), (2, 3, 2))
>>> from dualrate.prediction import Predictor
>>> one = Predictor(cfg, model, "di").predict(k=0, x=(0.0, 0.0), y=0.0, u_pi=1.0, u_pi_prev=0.0,
...                                           e=0.0, references=[0.0] * 4, u_held=0.0)
>>> bool(np.allclose(u[1], one.u_pi, rtol=0, atol=1e-12))
True
"""

from __future__ import annotations

import numpy as np

from dualrate.config import ControllerConfig
from dualrate.controllers.pd import PDKind
from dualrate.plant import FloatArray, Plant
from dualrate.simulate.batch.arrays import actuator_fn, on_arrays


class BatchPredictor:
    """Mirrors :class:`dualrate.prediction.Predictor` for ``R`` runs: states ``(R, nx)``,
    actions ``(R,)``.

    The PD actions are :meth:`dualrate.controllers.pd.PD.slot` itself, called on arrays (the
    predicted gains are the same for every run); the model is advanced by matrix products.
    """

    def __init__(self, config: ControllerConfig, model: Plant, kind: PDKind) -> None:
        self.config = config
        self.kind = kind
        tm = config.timing
        fast = model.discretise(tm.T)
        self.AT = fast.A.T.copy()
        self.bT = fast.B[:, 0].copy()
        self.CT = fast.C[0].copy()
        self.seg = model.segments(tm.t, tm.steps_per_period)
        self.act = actuator_fn(model) if config.predict_nonlinearities else (lambda u: u)
        self.slot = on_arrays(config.pd().slot)
        self.slot_mode = on_arrays(config.pd(config.tau_mode).slot)
        self.slot_wait = on_arrays(config.pd(config.wait_dd).slot)
        self.n_mode = tm.steps(config.tau_mode)
        self.n_wait = tm.steps(config.wait_dd)
        self.alpha = config.pi.alpha
        self.H = config.horizon

    def _period_di(
        self, x: FloatArray, u_pi: FloatArray, u_pi_prev: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Mirrors ``Predictor._period_di``: N actions, uniform, at ``T`` (3.20, 3.22)."""
        a = u_pi
        for j in range(self.config.timing.N):
            a = self.slot(j, u_pi, u_pi_prev)
            x = x @ self.AT + _outer(self.bT, self.act(a))
        return x, a

    def _period_dd(
        self,
        x: FloatArray,
        u_pi: FloatArray,
        u_pi_prev: FloatArray,
        u_held: FloatArray,
        first: bool,
    ) -> tuple[FloatArray, FloatArray]:
        """Mirrors ``Predictor._period_dd``: the held action on ``[0, tau)``, then the
        retuned actions, at ``t`` (3.19, 3.21)."""
        tm = self.config.timing
        slot, n_hold = (self.slot_mode, self.n_mode) if first else (self.slot_wait, self.n_wait)
        seg = self.seg
        n = min(n_hold, tm.steps_per_period)
        if n > 0:
            x = x @ seg.Apow[n].T + _outer(seg.Gam[n], self.act(u_held))
        a = u_held
        for j in range(tm.N):
            lo, hi = max(j * tm.L, n_hold), (j + 1) * tm.L
            if hi <= lo:
                continue
            a = slot(j, u_pi, u_pi_prev)
            x = x @ seg.Apow[hi - lo].T + _outer(seg.Gam[hi - lo], self.act(a))
        return x, a

    def predict(
        self,
        x: FloatArray,
        u_pi: FloatArray,
        u_pi_prev: FloatArray,
        e: FloatArray,
        references: FloatArray,
        u_held: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Mirrors :meth:`dualrate.prediction.Predictor.predict`: ``(u_pi, y, x, u_held)``
        estimated for periods k+1..k+H, of shapes ``(R, H)``, ``(R, H)``, ``(R, H, nx)`` and
        ``(R, H)`` (the fields of :class:`~dualrate.prediction.Prediction`, one row per run).

        ``references`` are ``r_k .. r_{k+H}``, the same for every run.
        """
        R, nx = x.shape
        H = self.H
        out_u = np.empty((R, H))
        out_y = np.empty((R, H))
        out_x = np.empty((R, H, nx))
        out_h = np.empty((R, H))
        cur, prev, err, held = u_pi, u_pi_prev, e, u_held
        xs = x
        for i in range(1, H + 1):
            if self.kind == "di":
                xs, held = self._period_di(xs, cur, prev)
            else:
                xs, held = self._period_dd(xs, cur, prev, held, first=i == 1)
            y_next = xs @ self.CT
            e_next = references[i] - y_next
            u_next = cur + e_next - self.alpha * err  # (3.23)
            out_u[:, i - 1] = u_next
            out_y[:, i - 1] = y_next
            out_x[:, i - 1] = xs
            out_h[:, i - 1] = held
            prev, cur, err = cur, u_next, e_next
        return out_u, out_y, out_x, out_h


def _outer(b: FloatArray, a: FloatArray) -> FloatArray:
    """``b * a[:, None]``, ``(R, nx)``, the same products made along the runs (a view of
    ``(nx, R)``): a broadcast along an axis of ``nx`` elements runs ``R`` short loops."""
    return (b[:, None] * a).T
