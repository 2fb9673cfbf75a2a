"""The remote's state estimators for all runs: :class:`BatchKalman`, :class:`BatchDifference`.

Each mirrors a member of :mod:`dualrate.estimation` for ``R`` runs: the estimate is an
array ``(R, n)`` and the Kalman covariance ``(R, n, n)``, one per run, since the losses,
and so the covariance's growth, differ per run. The calls take a mask of the runs they act
on, where the scalar remote calls its estimator for one run:
:meth:`~BatchEstimator.update` where the measurement arrived,
:meth:`~BatchEstimator.predict_only` (with the prediction's ``prior``) where it was lost.
Each estimator is built from the scalar one the scalar remote would run
(:meth:`System.new_estimator <dualrate.system.System.new_estimator>`), and takes its
matrices (``Phi``, ``Q``, ``R``) from it.

``applied`` is a :class:`BatchApplied`: the input of the previous period as the changes of
the model's effective input at the period's events and at the packet's arrival, from which
:meth:`BatchEstimator.propagate` integrates the period exactly, as
:meth:`StateEstimator.propagate <dualrate.estimation.StateEstimator.propagate>` does with
the pieces of :func:`~dualrate.estimation.applied_pieces`.

Examples
--------
>>> import numpy as np
>>> from dualrate.config import Timing
>>> from dualrate.estimation import KalmanEstimator
>>> from dualrate.plant import Plant
>>> from dualrate.sensing import Sensor
>>> p = Plant.from_tf([6.3], [1.0, 17.7, 0.0])
>>> one = KalmanEstimator(p, Timing(T=0.1, N=2, t=0.001), Sensor("output", 1e-4), 0.05)
>>> kf = BatchKalman(one, R=2, positions=np.array([0, 100]))
>>> applied = BatchApplied(np.array([[1.0, 1.0], [-1.0, -1.0]]), np.zeros(2), np.full(2, 200))
>>> x = kf.update(np.array([True, False]), np.array([0.0328, 0.0]), applied)
>>> one.reset()
>>> bool(np.allclose(x[0], one.update(0.0328, [(0, 1.0), (100, 0.0)]), rtol=0, atol=1e-15))
True
>>> x[1].tolist()
[0.0, 0.0]
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from dualrate.estimation import DifferenceEstimator, KalmanEstimator, StateEstimator
from dualrate.plant import FloatArray
from dualrate.simulate.batch.arrays import BoolArray, IntArray


@dataclass(frozen=True)
class BatchApplied:
    """What the actuators of ``R`` runs applied over one sensor period, for the estimator.

    The model's effective input (the commanded action through the model's actuator,
    :meth:`Plant.actuate <dualrate.plant.Plant.actuate>`, as the scalar estimator applies it
    to each piece) is piecewise constant; it is held as its changes, starting from 0 at the
    period start: the pieces of :func:`~dualrate.estimation.applied_pieces` written as
    steps.

    Attributes
    ----------
    dW : ndarray, shape (events, R)
        The change at each event of the actuator's schedule, in its order.
    dP : ndarray, shape (R,)
        The change at the packet's arrival.
    n_pkt : ndarray of int, shape (R,)
        The packet's arrival, basic periods after the period start (``L N``: none).
    """

    dW: FloatArray
    dP: FloatArray
    n_pkt: IntArray

    @classmethod
    def held(cls, w: FloatArray, n_events: int, LN: int) -> BatchApplied:
        """A period that applies the effective input ``w`` (``(R,)``) throughout, as the
        reference simulator logs the one before the first: ``((0, value),)``."""
        dW = np.zeros((n_events, len(w)))
        dW[0] = w
        return cls(dW, np.zeros(len(w)), np.full(len(w), LN, dtype=np.int64))


class BatchEstimator(ABC):
    """Mirrors :class:`dualrate.estimation.StateEstimator` for ``R`` runs.

    Parameters
    ----------
    scalar : StateEstimator
        The estimator one run's remote would run; its model and timing are used.
    R : int
        Runs.
    positions : ndarray of int
        The instants of the actuator's schedule events, basic periods after the period start
        (those of :class:`BatchApplied`'s ``dW``).
    """

    def __init__(self, scalar: StateEstimator, R: int, positions: IntArray) -> None:
        model, tm = scalar.model, scalar.timing
        self.LN = LN = tm.steps_per_period
        d = model.discretise(tm.t)
        seg = model.segments(tm.t, LN)  # as StateEstimator.__init__
        self.C = d.C[0].copy()
        self.Apow_T = seg.Apow[LN].T.copy()
        self.Gam = seg.Gam  # (LN + 1, n)
        self.gam_events = seg.Gam[LN - np.asarray(positions)]  # (events, n)
        self.x = np.zeros((R, model.order))

    def reset(self, x0: FloatArray) -> None:
        """Mirrors :meth:`StateEstimator.reset <dualrate.estimation.StateEstimator.reset>`:
        every run at rest in its row of ``x0`` (``(R, n)``)."""
        self.x = np.array(x0, dtype=float)

    def propagate(self, x: FloatArray, applied: BatchApplied) -> FloatArray:
        """Mirrors :meth:`StateEstimator.propagate
        <dualrate.estimation.StateEstimator.propagate>`: ``x`` (``(R, n)``) after one sensor
        period under ``applied``.

        The scalar sums the pieces, ``x <- A^m_i x + Gam[m_i] w_i``; over the period that is
        ``A^(L N) x + sum_e Gam[L N - n_e] dw_e`` with ``dw_e`` the input's change at
        instant ``n_e`` (``Gam[m] = sum_{i<m} A^i B``), the sum written here for all runs.
        """
        x = x @ self.Apow_T + applied.dW.T @ self.gam_events
        return x + self.Gam[self.LN - applied.n_pkt] * applied.dP[:, None]

    @abstractmethod
    def update(self, mask: BoolArray, y_meas: FloatArray, applied: BatchApplied) -> FloatArray:
        """The runs of ``mask`` received their measurement with position ``y_meas``
        (``(R,)``); ``applied`` is the input of the previous period. Returns the estimate
        of every run."""

    @abstractmethod
    def predict_only(self, mask: BoolArray, prior: FloatArray) -> FloatArray:
        """The runs of ``mask`` lost their measurement: they take the prediction stage's
        ``prior`` (``(R, n)``). Returns the estimate of every run."""


class BatchKalman(BatchEstimator):
    """Mirrors :class:`dualrate.estimation.KalmanEstimator` for ``R`` runs: the estimate
    ``(R, n)`` and the covariance ``P`` ``(R, n, n)`` per run; ``Phi``, ``Q`` and ``R`` are
    the scalar filter's."""

    def __init__(self, scalar: KalmanEstimator, R: int, positions: IntArray) -> None:
        super().__init__(scalar, R, positions)
        n = scalar.model.order
        self.Phi, self.Q, self.var = scalar.Phi, scalar.Q, scalar.R
        self.PhiT = self.Phi.T.copy()
        self.eye = np.eye(n)
        self.P = np.zeros((R, n, n))

    def reset(self, x0: FloatArray) -> None:
        """Mirrors :meth:`KalmanEstimator.reset <dualrate.estimation.KalmanEstimator.reset>`:
        at rest in ``x0`` with ``P = 0``."""
        super().reset(x0)
        self.P = np.zeros_like(self.P)

    def _grow(self, P: FloatArray) -> FloatArray:
        """Mirrors ``KalmanEstimator._grow``: ``Phi P Phi' + Q``, symmetrised, per run."""
        P = self.Phi @ P @ self.PhiT + self.Q
        return 0.5 * (P + P.swapaxes(1, 2))

    def update(self, mask: BoolArray, y_meas: FloatArray, applied: BatchApplied) -> FloatArray:
        """Mirrors :meth:`KalmanEstimator.update <dualrate.estimation.KalmanEstimator.update>`
        on the runs of ``mask``: predict over the previous period with ``applied``, correct
        with ``y_meas`` (Joseph form; ``K = 0`` where ``S = 0``)."""
        C, var = self.C, self.var
        x = self.propagate(self.x, applied)
        P = self._grow(self.P)
        PC = P @ C  # (R, n)
        S = PC @ C + var
        K = np.zeros_like(PC)
        np.divide(PC, S[:, None], out=K, where=S[:, None] > 0.0)
        x = x + K * (y_meas - x @ C)[:, None]
        IKC = self.eye - K[:, :, None] * C[None, None, :]
        P = IKC @ P @ IKC.swapaxes(1, 2) + var * (K[:, :, None] * K[:, None, :])
        P = 0.5 * (P + P.swapaxes(1, 2))
        if mask.all():  # the remote's every call: np.where's copy of x and P, without it
            self.x, self.P = x, P
        else:
            self.x = np.where(mask[:, None], x, self.x)
            self.P = np.where(mask[:, None, None], P, self.P)
        return self.x

    def predict_only(self, mask: BoolArray, prior: FloatArray) -> FloatArray:
        """Mirrors :meth:`KalmanEstimator.predict_only
        <dualrate.estimation.KalmanEstimator.predict_only>` with ``prior`` on the runs of
        ``mask``: the estimate becomes ``prior``, ``P`` grows."""
        self.x = np.where(mask[:, None], prior, self.x)
        self.P = np.where(mask[:, None, None], self._grow(self.P), self.P)
        return self.x


class BatchDifference(BatchEstimator):
    """Mirrors :class:`dualrate.estimation.DifferenceEstimator` for ``R`` runs: the table of
    backward differences ``d_i = NT^i x_i`` per run."""

    def __init__(self, scalar: DifferenceEstimator, R: int, positions: IntArray) -> None:
        super().__init__(scalar, R, positions)
        self.scale = scalar.timing.NT ** np.arange(scalar.model.order)  # as the scalar's

    def update(self, mask: BoolArray, y_meas: FloatArray, applied: BatchApplied) -> FloatArray:
        """Mirrors :meth:`DifferenceEstimator.update
        <dualrate.estimation.DifferenceEstimator.update>` on the runs of ``mask``: ``e_0 =
        y_meas``, ``e_i = e_(i-1) - d_(i-1)`` (``applied`` is not used)."""
        d = self.x * self.scale
        out = np.empty_like(d)
        e = np.asarray(y_meas, dtype=float)
        for i in range(d.shape[1]):
            out[:, i] = e
            e = e - d[:, i]
        self.x = np.where(mask[:, None], out / self.scale, self.x)
        return self.x

    def predict_only(self, mask: BoolArray, prior: FloatArray) -> FloatArray:
        """Mirrors :meth:`DifferenceEstimator.predict_only
        <dualrate.estimation.DifferenceEstimator.predict_only>` with ``prior`` on the runs of
        ``mask``."""
        self.x = np.where(mask[:, None], prior, self.x)
        return self.x


def batch_estimator(
    scalar: StateEstimator | None, R: int, positions: IntArray
) -> BatchEstimator | None:
    """The batch copy of ``scalar`` (``None`` for none).

    Raises
    ------
    ValueError
        ``scalar`` is an estimator the batch engine has no copy of.
    """
    if scalar is None:
        return None
    if isinstance(scalar, KalmanEstimator):
        return BatchKalman(scalar, R, positions)
    if isinstance(scalar, DifferenceEstimator):
        return BatchDifference(scalar, R, positions)
    raise ValueError(f"estimator: the batch engine has no copy of {type(scalar).__name__}")
