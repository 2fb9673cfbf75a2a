"""Base class of the state estimators and the ``applied`` input they propagate with.

An estimator lives at the remote side and gives, once per sensor period ``k``, the state
``x^_k`` the prediction stage resets from (paper 3.18) when the measurement carries the
position only (:class:`dualrate.sensing.Sensor` with ``measures="output"``). It is
sans-I/O: one call per period, no clock.

Calls
-----
``reset(x0)``
    The loop is at rest in ``x0`` (zeros by default): ``x0`` becomes the estimate of the
    period before the first measurement, as :meth:`RemoteController.start_at_rest
    <dualrate.nodes.RemoteController.start_at_rest>` handles "the measurement of period
    ``k-1``". A Kalman filter starts with ``P = 0``.
``update(y_meas, applied)``
    The measurement of period ``k`` arrived: propagate the estimate of period ``k-1`` over
    that period with ``applied``, then correct it with the measured position ``y_meas``.
``predict_only(applied)`` or ``predict_only(prior=x)``
    The measurement of period ``k`` was lost: propagate only. The remote does not know
    what the actuator applied (that travelled in the lost message), so it either passes
    the input it assumes, or, simplest, the prediction stage's own estimate ``x^_k``
    (:meth:`Prediction.at <dualrate.prediction.Prediction.at>`) as ``prior``; the estimate
    becomes ``prior`` and a Kalman filter still grows its covariance over the period.

``applied``
-----------
What the actuator really applied over the *previous* sensor period ``[(k-1) NT, k NT)``:
a sequence of pieces ``(n, u)``, ``n`` basic periods ``t`` from the period start at which
the commanded action ``u`` (c.a.u.) starts and holds until the next piece (or the period
end). The first ``n`` is 0, the ``n`` increase strictly and all are below ``L N``. The
estimator applies the model's actuator nonlinearity (:meth:`Plant.actuate
<dualrate.plant.Plant.actuate>`) to each ``u``, as the simulated plant does. The local
side measures it: it records ``(n, value)`` for every :class:`Action
<dualrate.nodes.Action>` of the period and :func:`applied_pieces` turns that log into the
pieces, which the measurement of period ``k`` carries.

Examples
--------
>>> applied_pieces([(0, 0.1), (0, 0.2), (40, 0.2), (100, 0.3)])
((0, 0.2), (100, 0.3))
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Iterable, Sequence

import numpy as np

from dualrate.config import Timing
from dualrate.plant import FloatArray, Plant
from dualrate.sensing import Sensor

Piece = tuple[int, float]
"""``(n, u)``: the commanded action ``u`` (c.a.u.) from ``n`` basic periods after the
period start."""

Applied = Sequence[Piece]
"""The pieces of one sensor period, ``n`` strictly increasing from 0."""


def applied_pieces(log: Iterable[tuple[int, float]]) -> tuple[Piece, ...]:
    """The pieces of a period from the actions the local applied, in event order.

    ``log`` holds ``(n, value)`` for each action of the period, ``n`` basic periods after
    its start and never decreasing. At one instant the last action counts (events at one
    instant happen in :class:`Event <dualrate.nodes.Event>` order); a piece that repeats
    the value in force is dropped.

    >>> applied_pieces([(0, 0.5), (50, 0.5), (100, -0.1)])
    ((0, 0.5), (100, -0.1))
    """
    out: list[Piece] = []
    last_n = -1
    for n, u in log:
        n, u = int(n), float(u)
        if n < last_n:
            raise ValueError("log: instants must not decrease")
        if out and out[-1][0] == n:
            out.pop()
        if not out or out[-1][1] != u:
            out.append((n, u))
        last_n = n
    return tuple(out)


def _finite(name: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite")
    return v


class StateEstimator(ABC):
    """Estimates the state ``x_k`` of the model at every sensor period from positions.

    Parameters
    ----------
    model : Plant
        The model the remote runs (output-derivative coordinates; its actuation is applied).
    timing : Timing
        Periods; the estimator works at ``NT`` and integrates the input at ``t``.
    sensor : Sensor
        The sensor whose positions arrive.
    """

    def __init__(self, model: Plant, timing: Timing, sensor: Sensor) -> None:
        self.model = model
        self.timing = timing
        self.sensor = sensor
        self._LN = timing.steps_per_period
        d = model.discretise(timing.t)
        self._seg = model.segments(timing.t, self._LN)
        self._C = d.C[0].copy()
        self._b = d.B[:, 0].copy()
        self._x = np.zeros(model.order)

    @property
    def x(self) -> FloatArray:
        """The current estimate ``x^_k`` (a copy)."""
        return self._x.copy()

    def reset(self, x0: Sequence[float] | FloatArray | None = None) -> None:
        """Start at rest in ``x0`` (zeros when ``None``), the estimate of the period before
        the first measurement."""
        self._x = self._state("x0", x0) if x0 is not None else np.zeros(self.model.order)

    @abstractmethod
    def update(self, y_meas: float, applied: Applied) -> FloatArray:
        """The measurement of the period arrived with position ``y_meas`` (m); ``applied``
        is the input of the previous period. Returns the new estimate."""

    @abstractmethod
    def predict_only(
        self, applied: Applied | None = None, *, prior: Sequence[float] | FloatArray | None = None
    ) -> FloatArray:
        """The measurement of the period was lost: propagate with ``applied``, or take the
        prediction stage's ``prior``; give exactly one. Returns the new estimate."""

    def propagate(self, x: FloatArray, applied: Applied) -> FloatArray:
        """``x`` after one sensor period under ``applied``, exact for the ZOH model at ``t``.

        >>> from dualrate.config import Timing
        >>> p = Plant.from_tf([6.3], [1.0, 17.7, 0.0])
        >>> from dualrate.estimation import DifferenceEstimator
        >>> est = DifferenceEstimator(p, Timing(T=0.1, N=2, t=0.001), Sensor("output"))
        >>> x = est.propagate(np.zeros(2), [(0, 1.0), (100, 0.0)])
        >>> [round(float(v), 6) for v in x]
        [0.032751, 0.0503]
        """
        seg = self._seg
        pieces = self._check(applied)
        for i, (n, u) in enumerate(pieces):
            m = (pieces[i + 1][0] if i + 1 < len(pieces) else self._LN) - n
            x = seg.Apow[m] @ x + seg.Gam[m] * float(self.model.actuate(u))
        return x

    def _check(self, applied: Applied) -> list[Piece]:
        pieces: list[Piece] = []
        for piece in applied:
            try:
                n, u = piece
            except (TypeError, ValueError):
                raise ValueError("applied: each piece must be a pair (n, u)") from None
            if isinstance(n, bool) or not isinstance(n, int | np.integer):
                raise ValueError("applied: each n must be an integer")
            if not pieces and n != 0:
                raise ValueError("applied: the first piece must start at n = 0")
            if (pieces and n <= pieces[-1][0]) or n >= self._LN:
                raise ValueError(f"applied: n must increase strictly and stay below {self._LN}")
            pieces.append((int(n), _finite("applied", u)))
        if not pieces:
            raise ValueError("applied: at least one piece (n = 0) is needed")
        return pieces

    def _state(self, name: str, x: Sequence[float] | FloatArray) -> FloatArray:
        v = np.asarray(x, dtype=float)
        if v.shape != (self.model.order,):
            raise ValueError(f"{name}: needs {self.model.order} states")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: must be finite")
        return v.copy()

    def _prior(
        self, applied: Applied | None, prior: Sequence[float] | FloatArray | None
    ) -> FloatArray:
        """The propagated estimate of a lost period: from ``applied`` or ``prior``."""
        if prior is not None:
            if applied is not None:
                raise ValueError("applied: give either applied or prior, not both")
            return self._state("prior", prior)
        if applied is None:
            raise ValueError("applied: give applied or prior")
        return self.propagate(self._x, applied)

    def _measurement(self, y_meas: float) -> float:
        return _finite("y_meas", y_meas)
