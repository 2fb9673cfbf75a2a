"""Prediction stage at the remote side (paper 3.18-3.23).

Each sensor period the stage resets its state from the sensed (or estimated) ``x_k``
(3.18), then iterates ``i = 1..H``: it builds the N PD actions of period ``k+i-1`` from
the PI actions (3.19 for DD, 3.20 for DI), simulates the model over that period (3.21 at
the basic period with the non-uniform pattern for DD, 3.22 at T with the uniform pattern
for DI) and forms the next PI estimate from the estimated output (3.23).

Examples
--------
>>> from dualrate.config import ControllerConfig, Timing
>>> from dualrate.plant import Plant
>>> cfg = ControllerConfig(Timing(T=0.1, N=2, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=3)
>>> model = Plant.from_tf([6.3], [1.0, 17.7, 0.0])
>>> pred = Predictor(cfg, model, "di")
>>> p = pred.predict(k=0, x=(0.0, 0.0), y=0.0, u_pi=0.0, u_pi_prev=0.0, e=0.0,
...                  references=[0.0, 0.0, 0.0, 0.0], u_held=0.0)
>>> p.u_pi
(0.0, 0.0, 0.0)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from dualrate.config import ControllerConfig
from dualrate.controllers.pd import PD, PDKind
from dualrate.plant import FloatArray, Plant


@dataclass(frozen=True)
class Prediction:
    """Estimates made at period ``k`` for periods ``k+1 .. k+H``.

    Attributes
    ----------
    k : int
        Period the prediction was made at.
    u_pi : tuple of float
        ``u^_PI,k+i``, i = 1..H.
    y : tuple of float
        ``y^_k+i``.
    x : tuple of tuple of float
        ``x^_k+i``.
    u_held : tuple of float
        The action in force at the start of period ``k+i`` (the last action of ``k+i-1``).
    """

    k: int
    u_pi: tuple[float, ...]
    y: tuple[float, ...]
    x: tuple[tuple[float, ...], ...]
    u_held: tuple[float, ...]

    def at(self, k: int) -> tuple[float, float, tuple[float, ...], float] | None:
        """``(u_pi, y, x, u_held)`` estimated for period ``k``, or ``None``."""
        i = k - self.k - 1
        if 0 <= i < len(self.u_pi):
            return self.u_pi[i], self.y[i], self.x[i], self.u_held[i]
        return None


class Predictor:
    """The cascade of Figure 2 for one PD kind.

    Parameters
    ----------
    config : ControllerConfig
        Gains, timing, horizon and the DD schedule.
    model : Plant
        The model the prediction runs (it may differ from the real plant).
    kind : {"di", "dd"}
        Which fast PD the actuator runs, hence which pattern is predicted.
    """

    def __init__(self, config: ControllerConfig, model: Plant, kind: PDKind) -> None:
        if kind not in ("di", "dd"):
            raise ValueError("kind: must be 'di' or 'dd'")
        self.config = config
        self.model = model
        self.kind = kind
        tm = config.timing
        self._fast = model.discretise(tm.T)
        self._seg = model.segments(tm.t, tm.steps_per_period)
        self._actuate = (
            model.actuation.on_floats() if config.predict_nonlinearities else (lambda u: u)
        )
        self._pd = config.pd()
        self._pd_mode = config.pd(config.tau_mode)
        self._pd_wait = config.pd(config.wait_dd)
        self._n_mode = tm.steps(config.tau_mode)
        self._n_wait = tm.steps(config.wait_dd)
        # The same matrices as nested tuples of floats: for the 2-3 states of these plants,
        # plain float arithmetic is several times faster than numpy's per-call overhead.
        self._fA = _rows(self._fast.A)
        self._fb = tuple(float(v) for v in self._fast.B[:, 0])
        self._fC = tuple(float(v) for v in self._fast.C[0])
        self._sA, self._sG = self._seg.rows
        self._N, self._L, self._LN = tm.N, tm.L, tm.steps_per_period
        self._alpha = config.pi.alpha
        self._affine = affine_of(len(self._fb))
        self._dot = dot_of(len(self._fC))
        self._dd_plans = {first: self._dd_plan(first) for first in (True, False)}

    def _dd_plan(self, first: bool) -> tuple[PD, tuple[Rows, Vector] | None, DDSlots]:
        """What :meth:`_period_dd` walks, the same for every period: the PD, the held
        action's segment ``[0, tau)`` (``None`` if empty), and each slot ``j`` that acts,
        from ``max(jL, tau)`` to ``(j+1)L``, with its segment's matrices."""
        L, LN = self._L, self._LN
        pd, n_hold = (self._pd_mode, self._n_mode) if first else (self._pd_wait, self._n_wait)
        n = min(n_hold, LN)
        held = (self._sA[n], self._sG[n]) if n > 0 else None
        slots = []
        for j in range(self._N):
            lo, hi = max(j * L, n_hold), (j + 1) * L
            if hi > lo:
                slots.append((j, self._sA[hi - lo], self._sG[hi - lo]))
        return pd, held, tuple(slots)

    def _period_di(
        self, x: tuple[float, ...], u_pi: float, u_pi_prev: float
    ) -> tuple[tuple[float, ...], float]:
        # Slot 0 carries the derivative kick; every later slot has the same action
        # (PD.slot), so it is formed and actuated once.
        A, b, affine, slot, actuate = self._fA, self._fb, self._affine, self._pd.slot, self._actuate
        a = slot(0, u_pi, u_pi_prev)
        x = affine(A, x, b, float(actuate(a)))
        if self._N > 1:
            a = slot(1, u_pi, u_pi_prev)
            w = float(actuate(a))
            for _ in range(1, self._N):
                x = affine(A, x, b, w)
        return x, a

    def _period_dd(
        self, x: tuple[float, ...], u_pi: float, u_pi_prev: float, u_held: float, first: bool
    ) -> tuple[tuple[float, ...], float]:
        # [0, tau): the held action; then slot j from max(jL, tau) to (j+1)L (_dd_plan).
        pd, held, slots = self._dd_plans[first]
        affine, actuate = self._affine, self._actuate
        if held is not None:
            x = affine(held[0], x, held[1], float(actuate(u_held)))
        a = u_held
        for j, A, G in slots:
            a = pd.slot(j, u_pi, u_pi_prev)
            x = affine(A, x, G, float(actuate(a)))
        return x, a

    def predict(
        self,
        *,
        k: int,
        x: Sequence[float] | FloatArray,
        y: float,
        u_pi: float,
        u_pi_prev: float,
        e: float,
        references: Sequence[float],
        u_held: float,
    ) -> Prediction:
        """Estimates for periods ``k+1 .. k+H`` from the (actual or estimated) period k.

        Parameters
        ----------
        k : int
            Current sensor period.
        x, y : state and output at ``k NT`` (actual or estimated), used to reset (3.18).
        u_pi : float
            PI action of period k (actual or estimated).
        u_pi_prev : float
            PI action of period k-1 (the rate converter's previous value).
        e : float
            Error ``r_k - y_k`` that produced ``u_pi``.
        references : sequence of float
            ``r_k .. r_{k+H}``.
        u_held : float
            Action in force at ``k NT`` (DD: held over ``[0, tau)``).
        """
        H = self.config.horizon
        if len(references) < H + 1:
            raise ValueError("references: need r_k .. r_{k+H}")
        alpha, dot, C, di = self._alpha, self._dot, self._fC, self.kind == "di"
        xs = tuple(map(float, x))
        out_u: list[float] = []
        out_y: list[float] = []
        out_x: list[tuple[float, ...]] = []
        out_h: list[float] = []
        cur, prev, err, held = u_pi, u_pi_prev, e, u_held
        for i in range(1, H + 1):
            if di:
                xs, held = self._period_di(xs, cur, prev)
            else:
                xs, held = self._period_dd(xs, cur, prev, held, i == 1)
            y_next = dot(C, xs)
            e_next = references[i] - y_next
            u_next = cur + e_next - alpha * err  # (3.23)
            out_u.append(u_next)
            out_y.append(y_next)
            out_x.append(xs)
            out_h.append(held)
            prev, cur, err = cur, u_next, e_next
        return Prediction(k, tuple(out_u), tuple(out_y), tuple(out_x), tuple(out_h))


def _rows(M: FloatArray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in M)


Vector = tuple[float, ...]
Rows = tuple[tuple[float, ...], ...]
DDSlots = tuple[tuple[int, Rows, Vector], ...]


def _dot(a: Vector, x: Vector) -> float:
    acc = 0.0
    for ai, xi in zip(a, x, strict=True):
        acc += ai * xi
    return acc


def _affine(A: Rows, x: Vector, b: Vector, u: float) -> Vector:
    """``A x + b u`` on tuples."""
    return tuple(_dot(row, x) + bi * u for row, bi in zip(A, b, strict=True))


def _dot2(a: Vector, x: Vector) -> float:
    return 0.0 + a[0] * x[0] + a[1] * x[1]


def _affine2(A: Rows, x: Vector, b: Vector, u: float) -> Vector:
    (a00, a01), (a10, a11) = A
    x0, x1 = x
    return (0.0 + a00 * x0 + a01 * x1 + b[0] * u, 0.0 + a10 * x0 + a11 * x1 + b[1] * u)


def _dot3(a: Vector, x: Vector) -> float:
    return 0.0 + a[0] * x[0] + a[1] * x[1] + a[2] * x[2]


def _affine3(A: Rows, x: Vector, b: Vector, u: float) -> Vector:
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    x0, x1, x2 = x
    return (
        0.0 + a00 * x0 + a01 * x1 + a02 * x2 + b[0] * u,
        0.0 + a10 * x0 + a11 * x1 + a12 * x2 + b[1] * u,
        0.0 + a20 * x0 + a21 * x1 + a22 * x2 + b[2] * u,
    )


def dot_of(n: int) -> Callable[[Vector, Vector], float]:
    """``a . x`` for vectors of ``n`` floats, summed as ``0.0 + a0 x0 + a1 x1 + ...`` from the
    left: the loop of :func:`_dot` written out for the orders of these plants (2 and 3), so
    that every result is the same float.

    >>> dot_of(2)((1.0, 2.0), (3.0, 4.0)) == _dot((1.0, 2.0), (3.0, 4.0)) == 11.0
    True
    """
    return {2: _dot2, 3: _dot3}.get(n, _dot)


def affine_of(n: int) -> Callable[[Rows, Vector, Vector, float], Vector]:
    """``A x + b u`` for ``n`` states, as :func:`_affine` sums it (:func:`dot_of`)."""
    return {2: _affine2, 3: _affine3}.get(n, _affine)
