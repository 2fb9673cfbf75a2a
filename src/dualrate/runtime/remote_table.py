"""The remote controllers of many plants as rows of arrays: :class:`ControllerTable`.

Each row is one plant's :class:`~dualrate.nodes.RemoteController` (slow PI + prediction
stage), its state held as arrays so that a batch of measurements, one per plant, is
answered by one call: the PI update on arrays, the prediction stage of the batch engine
(:class:`~dualrate.simulate.batch.predictor.BatchPredictor`, the one vectorised prediction)
and, when the measurements carry the position only, the batch engine's estimator
(:func:`~dualrate.simulate.batch.estimator.batch_estimator`), whose matrices are computed
once for every plant. Unlike the batch engine's runs, each row is at its own period ``k``,
so the references are gathered per row.

A measurement's applied pieces ``(n, u)`` become a
:class:`~dualrate.simulate.batch.estimator.BatchApplied` whose events are every basic
instant of the period: the change of the effective input at each piece's ``n``.

Examples
--------
>>> import numpy as np
>>> from dualrate.scenarios import load_scenario
>>> from dualrate.strategies import get
>>> from dualrate.nodes import RemoteController
>>> from dualrate.messages import Measurement
>>> sc = load_scenario("paper")
>>> table = ControllerTable(sc.system(), get("di-p"))
>>> rows = np.array([table.add(0), table.add(0)])
>>> u_pi = table.on_measurements(rows, np.zeros(2, dtype=np.int64), np.array([0.0, 0.01]),
...                              np.array([[0.0, 0.0], [0.01, 0.0]]), np.zeros(2))
>>> one = RemoteController.for_system(sc.system(), get("di-p"))
>>> _ = one.start_at_rest(0)
>>> want = one.on_measurement(Measurement(k=0, y=0.01, x=(0.01, 0.0))).u_pi
>>> bool(np.allclose(u_pi[1], want, rtol=0, atol=1e-12))
True
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dualrate.plant import FloatArray
from dualrate.simulate.batch.arrays import BoolArray, IntArray, actuator_fn, on_arrays
from dualrate.simulate.batch.estimator import (
    BatchApplied,
    BatchEstimator,
    BatchKalman,
    batch_estimator,
)
from dualrate.simulate.batch.predictor import BatchPredictor
from dualrate.strategies import Strategy
from dualrate.system import System

_GROW = 256
"""Rows added when the table is full."""


class ControllerTable:
    """Mirrors :class:`dualrate.nodes.RemoteController` for many plants, one row each.

    Parameters
    ----------
    system : System
        Controller, model, reference, sensor and estimator, the same for every plant.
    strategy : Strategy
        PD kind and whether the prediction stage runs.

    Notes
    -----
    The rows of one call must be distinct. Row ``i``'s state: the PI's ``u_prev`` and
    ``e_prev``, the last measured output, the last prediction (made at period ``k_last``)
    and, with an estimator, its estimate (and Kalman covariance).
    """

    def __init__(self, system: System, strategy: Strategy) -> None:
        config = system.config
        tm = config.timing
        self.prediction = strategy.prediction and config.horizon > 0
        self.H = H = config.horizon if self.prediction else 0
        self.skip = config.lr_loss_without_prediction == "skip"
        self.pi_update = on_arrays(config.pi.update)
        self.predictor = (
            BatchPredictor(config, system.model, strategy.kind) if self.prediction else None
        )
        self.LN = tm.steps_per_period
        self.estimator = batch_estimator(
            system.new_estimator(strategy.prediction), 0, np.arange(self.LN)
        )
        self.actuate = actuator_fn(system.model)
        self.C = system.model.discretise(tm.NT).C[0].copy()
        self.NT = tm.NT
        self.reference = system.reference
        self._r: dict[int, float] = {}
        self.nx = nx = system.model.order
        self.u_prev = np.zeros(0)
        self.e_prev = np.zeros(0)
        self.last_y = np.zeros(0)
        self.has_y = np.zeros(0, dtype=bool)
        self.k_last = np.zeros(0, dtype=np.int64)
        self.P_u = np.zeros((0, H))
        self.P_y = np.zeros((0, H))
        self.P_x = np.zeros((0, H, nx))
        self.P_h = np.zeros((0, H))
        self.est_x = np.zeros((0, nx))
        self.est_P = np.zeros((0, nx, nx))
        self._free: list[int] = []
        self._pending: dict[int, int] = {}  # row -> k of the rows added, not at rest yet

    # -- rows ------------------------------------------------------------------------------
    def add(self, k: int) -> int:
        """A new plant whose loop is at rest before period ``k``; returns its row. Mirrors
        :meth:`RemoteController.start_at_rest <dualrate.nodes.RemoteController.start_at_rest>`
        with ``y = 0`` and ``x = 0`` (the packet it makes is not sent). The rows added since
        the last call are brought to rest together by the next call that uses the table
        (:meth:`_settle`): a remote that many plants reach at once pays one vectorised step
        for them, not one each."""
        if not self._free:
            self._grow()
        row = self._free.pop()
        self.est_x[row] = 0.0
        self.est_P[row] = 0.0
        self.u_prev[row] = self.e_prev[row] = 0.0
        self._pending[row] = k
        return row

    def release(self, row: int) -> None:
        """The plant of ``row`` is gone; the row may serve another."""
        self._pending.pop(row, None)
        self._free.append(row)

    def _settle(self) -> None:
        """The rest step of the rows added since the last call, as one batch."""
        if not self._pending:
            return
        rows = np.fromiter(self._pending, dtype=np.int64, count=len(self._pending))
        k = np.fromiter(self._pending.values(), dtype=np.int64, count=len(rows))
        self._pending.clear()
        zero = np.zeros(len(rows))
        self._step(rows, k - 1, zero, np.zeros((len(rows), self.nx)), zero)
        self.last_y[rows], self.has_y[rows] = 0.0, True

    def _grow(self) -> None:
        n = len(self.u_prev)
        self._free.extend(range(n + _GROW - 1, n - 1, -1))

        def more(a: Any) -> Any:
            return np.concatenate([a, np.zeros((_GROW, *a.shape[1:]), dtype=a.dtype)])

        self.u_prev, self.e_prev, self.last_y = map(more, (self.u_prev, self.e_prev, self.last_y))
        self.has_y, self.k_last = more(self.has_y), more(self.k_last)
        self.P_u, self.P_y, self.P_x, self.P_h = map(more, (self.P_u, self.P_y, self.P_x, self.P_h))
        self.est_x, self.est_P = more(self.est_x), more(self.est_P)

    # -- periods ---------------------------------------------------------------------------
    def applied(self, pieces: Sequence[Sequence[tuple[int, float]]]) -> BatchApplied:
        """The pieces ``(n, u)`` of each row's measurement as a :class:`BatchApplied` whose
        events are the basic instants ``0 .. L N - 1``: the effective input's change at each
        piece's ``n`` (``Plant.actuate`` of ``u``, as the scalar estimator applies it)."""
        R = len(pieces)
        w = self.actuate(np.array([u for p in pieces for _, u in p], dtype=float)).tolist()
        dW = np.zeros((self.LN, R))
        i = 0
        for r, p in enumerate(pieces):
            prev = 0.0
            for n, _ in p:  # the n of a row's pieces are distinct (protocol)
                dW[n, r] = w[i] - prev
                prev = w[i]
                i += 1
        return BatchApplied(dW, np.zeros(R), np.full(R, self.LN, dtype=np.int64))

    def on_measurements(
        self,
        rows: IntArray,
        k: IntArray,
        y: FloatArray,
        x: FloatArray,
        u_last: FloatArray,
        applied: BatchApplied | None = None,
    ) -> FloatArray:
        """Mirrors :meth:`RemoteController.on_measurement
        <dualrate.nodes.RemoteController.on_measurement>` for ``rows``, the measurement of
        period ``k[i]`` in row ``rows[i]``; returns the packets' ``u_pi``, ``(R, H + 1)``.
        With an estimator, ``x`` is not used and ``applied`` is required."""
        self._settle()
        est = self.estimator
        if est is not None:
            if applied is None:
                raise ValueError("applied: required when the remote estimates the state")
            self._load_estimate(est, rows)
            x = est.update(np.ones(len(rows), dtype=bool), y, applied)
            self._keep_estimate(est, rows)
            y = x @ self.C
        out = self._step(rows, k, y, x, u_last)
        self.last_y[rows], self.has_y[rows] = y, True
        return out

    def on_timeouts(self, rows: IntArray, k: IntArray) -> tuple[BoolArray, FloatArray]:
        """Mirrors :meth:`RemoteController.on_timeout
        <dualrate.nodes.RemoteController.on_timeout>` for ``rows`` at periods ``k``
        (each the one after its row's last); returns ``(has_packet, u_pi)``."""
        self._settle()
        R = len(rows)
        if self.predictor is not None:
            i = k - self.k_last[rows] - 1
            if np.any((i < 0) | (i >= self.H)):
                raise ValueError("k: beyond the last prediction of its row")
            y, x = self.P_y[rows, i], self.P_x[rows, i]
            est = self.estimator
            if est is not None:
                self._load_estimate(est, rows)
                est.predict_only(np.ones(R, dtype=bool), x)
                self._keep_estimate(est, rows)
            return np.ones(R, dtype=bool), self._step(rows, k, y, x, self.P_h[rows, i])
        sending = self.has_y[rows] & (not self.skip)
        out = np.zeros((R, 1))
        s = rows[sending]
        y = self.last_y[s]
        out[sending] = self._step(s, k[sending], y, np.zeros((len(s), 0)), np.zeros_like(y))
        return sending, out

    def _load_estimate(self, est: BatchEstimator, rows: IntArray) -> None:
        est.x = self.est_x[rows]
        if isinstance(est, BatchKalman):
            est.P = self.est_P[rows]

    def _keep_estimate(self, est: BatchEstimator, rows: IntArray) -> None:
        self.est_x[rows] = est.x
        if isinstance(est, BatchKalman):
            self.est_P[rows] = est.P

    def _refs(self, k: IntArray) -> FloatArray:
        """``r((k + i) NT)``, ``i = 0 .. H``, per row: ``(R, H + 1)``."""
        r, ref, NT = self._r, self.reference, self.NT
        out = []
        for kk in k.tolist():
            for i in range(kk, kk + self.H + 1):
                if i not in r:
                    r[i] = float(ref(i * NT))
                out.append(r[i])
        return np.array(out).reshape(len(k), self.H + 1)

    def _step(
        self,
        rows: IntArray,
        k: IntArray,
        y: FloatArray,
        x: FloatArray,
        u_held: FloatArray,
    ) -> FloatArray:
        """Mirrors ``RemoteController._step`` (the caller keeps the measured output)."""
        refs = self._refs(k)
        r = refs[:, 0]
        u_prev = self.u_prev[rows]
        u = self.pi_update(u_prev, self.e_prev[rows], r, y)
        e = r - y
        out = np.empty((len(rows), self.H + 1))
        out[:, 0] = u
        if self.predictor is not None:
            # references (H + 1, R): row i of the horizon is r_{k+i} of every plant.
            P = self.predictor.predict(x, u, u_prev, e, refs.T, u_held)
            self.P_u[rows], self.P_y[rows], self.P_x[rows], self.P_h[rows] = P
            self.k_last[rows] = k
            out[:, 1:] = P[0]
        self.u_prev[rows], self.e_prev[rows] = u, e
        return out
