"""Plant: a continuous LTI model, its ZOH discretisations and the actuator nonlinearities.

The plant is a transfer function ``num(s) / den(s)``. Its state is kept in
*output-derivative* coordinates, ``z = O x`` with ``O`` the observability matrix of any
minimal realisation, so that for an all-pole plant such as the crane axis
``6.3 / (s (s + 17.7))`` the state is ``[y, dy/dt]``. The sensed state ``x_k`` of a
measurement (paper 3.18) is therefore physical and is shared by a plant and a mismatched
model of it.

Realisation and discretisation need numpy and :mod:`scipy.linalg` only, and take the
same floating-point steps as python-control's ``ss`` and ``c2d(..., "zoh")`` (through
``scipy.signal.tf2ss`` and ``cont2discrete``), so the matrices are the same to the bit.
A python-control model is accepted as input (:meth:`Plant.from_control`); python-control
is imported only then.

Examples
--------
>>> p = Plant.from_tf([6.3], [1.0, 17.7, 0.0], saturation=1.0)
>>> d = p.discretise(0.1)
>>> d.A.shape, d.B.shape, d.C.shape
((2, 2), (2, 1), (1, 2))
>>> round(float(p.actuate(3.0)), 3)
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from dualrate.actuation import Actuation, DeadZoneModel

if TYPE_CHECKING:
    import control

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Discrete:
    """ZOH discretisation ``x+ = A x + B u``, ``y = C x`` at period ``dt`` (seconds)."""

    dt: float
    A: FloatArray
    B: FloatArray
    C: FloatArray

    def step(self, x: FloatArray, u: float) -> FloatArray:
        """One period with constant input ``u``."""
        return self.A @ x + self.B[:, 0] * u

    def output(self, x: FloatArray) -> float:
        """Output ``C x``."""
        return float(self.C[0] @ x)


_STACKED_MAX = 1024
"""The longest interval :meth:`Segments.advance` takes with its stacked rows (they take
``(n + 2) n_x`` floats each, so at most about 8 MB per segments of a 2-state model)."""


@dataclass(frozen=True)
class Segments:
    """Precomputed powers to advance ``n`` periods of a :class:`Discrete` at once.

    ``Apow[n] = A^n`` and ``Gam[n] = sum_{m<n} A^m B``, for ``n = 0..n_max``, so that
    ``x_{l+n} = Apow[n] x_l + Gam[n] u`` for a constant input, and the outputs inside the
    interval are ``CA[:n] @ x_l + CG[:n] * u`` (one matrix product).
    """

    Apow: FloatArray
    Gam: FloatArray
    CA: FloatArray
    CG: FloatArray

    @classmethod
    def build(cls, d: Discrete, n_max: int) -> Segments:
        nx = d.A.shape[0]
        Apow = np.empty((n_max + 1, nx, nx))
        Gam = np.empty((n_max + 1, nx))
        Apow[0] = np.eye(nx)
        Gam[0] = 0.0
        b = d.B[:, 0]
        for n in range(1, n_max + 1):
            Apow[n] = d.A @ Apow[n - 1]
            Gam[n] = Gam[n - 1] + Apow[n - 1] @ b
        CA = np.einsum("j,njk->nk", d.C[0], Apow)
        CG = Gam @ d.C[0]
        return cls(Apow, Gam, CA, CG)

    @cached_property
    def rows(self) -> tuple[list[tuple[tuple[float, ...], ...]], list[tuple[float, ...]]]:
        """``Apow`` and ``Gam`` as nested tuples of floats, for plain float arithmetic
        (:class:`dualrate.prediction.Predictor`); made once per segments."""
        return (
            [tuple(map(tuple, a)) for a in self.Apow.tolist()],
            [tuple(g) for g in self.Gam.tolist()],
        )

    @cached_property
    def _stacked(self) -> list[tuple[FloatArray, FloatArray] | None]:
        """``([CA[:n]; Apow[n]], [CG[:n]; Gam[n]])`` by ``n``, each made when first used."""
        return [None] * min(len(self.Apow), _STACKED_MAX + 1)

    def advance(self, x: FloatArray, u: float, n: int) -> tuple[FloatArray, FloatArray]:
        """Outputs at the ``n`` instants of the interval and the state after it.

        The outputs and the state come from one product with the rows ``CA[:n]`` and
        ``Apow[n]`` stacked (up to :data:`_STACKED_MAX` instants): half the calls, the same
        row products and sums, so the same floats."""
        stacked = self._stacked
        if n < len(stacked):
            m = stacked[n]
            if m is None:
                m = stacked[n] = (
                    np.concatenate((self.CA[:n], self.Apow[n])),
                    np.concatenate((self.CG[:n], self.Gam[n])),
                )
            out = m[0] @ x
            out += m[1] * u
            return out[:n], out[n:]
        y = self.CA[:n] @ x + self.CG[:n] * u
        return y, self.Apow[n] @ x + self.Gam[n] * u


@dataclass(frozen=True)
class Continuous:
    """Continuous state-space model ``dx/dt = A x + B u``, ``y = C x``."""

    A: FloatArray
    B: FloatArray
    C: FloatArray


def _trim(coefficients: tuple[float, ...]) -> tuple[float, ...]:
    """Leading zeros stripped, at least one coefficient kept (as python-control does)."""
    i = 0
    while i < len(coefficients) - 1 and coefficients[i] == 0.0:
        i += 1
    return coefficients[i:]


def _controller_form(num: tuple[float, ...], den: tuple[float, ...]) -> Continuous:
    """Controller canonical realisation of a strictly proper ``num / den``.

    The steps of ``scipy.signal.tf2ss`` for a SISO model, one for one.
    """
    d = np.asarray(den, dtype=float)
    n = np.asarray(num, dtype=float)
    n, d = n / d[0], d / d[0]
    K = len(d)
    n = np.hstack((np.zeros(K - len(n)), n))
    A = np.r_[-np.array([d[1:]]), np.eye(K - 2, K - 1)]
    B = np.eye(K - 1, 1)
    C = np.array([n[1:]]) - np.outer(n[:1], d[1:])
    return Continuous(A, B, C)


def _output_derivative_form(sys: Continuous) -> Continuous:
    A, B, C = sys.A, sys.B, sys.C
    O = np.zeros((A.shape[0], A.shape[0]))
    O[:1] = C
    for k in range(1, A.shape[0]):
        O[k : k + 1] = np.dot(O[k - 1 : k], A)
    if np.linalg.matrix_rank(O) < A.shape[0]:
        raise ValueError("plant: realisation is not observable")
    Oi = np.linalg.inv(O)
    return Continuous(O @ A @ Oi, O @ B, C @ Oi)


@dataclass(frozen=True)
class Plant:
    """A SISO continuous LTI plant ``num(s) / den(s)`` with its actuator.

    Parameters
    ----------
    num, den : tuple of float
        Numerator and denominator coefficients, highest power first; strictly proper
        (``len(num) < len(den)`` once leading zeros are stripped).
    actuation : Actuation
        Saturation and dead zone of the actuator.

    Examples
    --------
    >>> p = Plant((6.3,), (1.0, 17.7, 0.0))
    >>> p.order
    2
    >>> p.ss.C
    array([[1., 0.]])
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    actuation: Actuation = field(default_factory=Actuation)

    def __post_init__(self) -> None:
        num = _trim(tuple(float(c) for c in self.num))
        den = _trim(tuple(float(c) for c in self.den))
        if not all(math.isfinite(c) for c in num):
            raise ValueError("num: coefficients must be finite")
        if not all(math.isfinite(c) for c in den):
            raise ValueError("den: coefficients must be finite")
        if den[0] == 0.0:
            raise ValueError("den: must not be zero")
        if len(num) >= len(den):
            raise ValueError("plant: model must be strictly proper")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    @classmethod
    def from_tf(
        cls,
        num: list[float] | FloatArray,
        den: list[float] | FloatArray,
        *,
        saturation: float | None = None,
        dead_zone: float | None = None,
        dead_zone_model: DeadZoneModel = "shift",
        compensation: bool = False,
    ) -> Plant:
        """Plant from numerator and denominator coefficients (highest power first)."""
        return cls(
            tuple(num),
            tuple(den),
            Actuation(saturation, dead_zone, dead_zone_model, compensation),
        )

    @classmethod
    def from_control(
        cls,
        sys: control.TransferFunction | control.StateSpace,
        actuation: Actuation | None = None,
    ) -> Plant:
        """Plant from a continuous-time SISO python-control model.

        >>> import control
        >>> Plant.from_control(control.tf([6.3], [1.0, 17.7, 0.0])).den
        (1.0, 17.7, 0.0)
        """
        import control

        if not isinstance(sys, control.TransferFunction | control.StateSpace):
            raise ValueError("plant: model must be a control.TransferFunction or StateSpace")
        if not control.isctime(sys, strict=True):
            raise ValueError("plant: model must be continuous-time")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ValueError("plant: model must be SISO")
        tf = control.tf(sys)
        num = tuple(float(c) for c in np.real(tf.num[0][0]))
        den = tuple(float(c) for c in np.real(tf.den[0][0]))
        return cls(num, den, Actuation() if actuation is None else actuation)

    @cached_property
    def ss(self) -> Continuous:
        """State-space model in output-derivative coordinates."""
        return _output_derivative_form(_controller_form(self.num, self.den))

    @property
    def order(self) -> int:
        """Number of states."""
        return int(self.ss.A.shape[0])

    def discretise(self, dt: float) -> Discrete:
        """ZOH discretisation at period ``dt`` (seconds).

        The matrix exponential of the augmented matrix ``[[A, B], [0, 0]] dt``, as
        ``scipy.signal.cont2discrete`` computes it for ``"zoh"``. Each period is
        discretised once per plant and remembered.
        """
        if not dt > 0:
            raise ValueError("dt: must be positive")
        cache = self._discretisations
        d = cache.get(dt)
        if d is None:
            from scipy.linalg import expm

            ss = self.ss
            n, m = ss.B.shape
            em = np.vstack((np.hstack((ss.A, ss.B)), np.zeros((m, n + m))))
            ms = expm(dt * em)[:n, :]
            d = cache[dt] = Discrete(dt, ms[:, :n], ms[:, n:], ss.C)
        return d

    @cached_property
    def _discretisations(self) -> dict[float, Discrete]:
        return {}

    def segments(self, dt: float, n_max: int) -> Segments:
        """:meth:`Segments.build` of :meth:`discretise` at ``dt`` up to ``n_max`` periods,
        built once per plant and remembered (its arrays are read-only, since every
        simulation of the plant shares them)."""
        cache = self._segments
        seg = cache.get((dt, n_max))
        if seg is None:
            seg = cache[dt, n_max] = Segments.build(self.discretise(dt), n_max)
            for a in (seg.Apow, seg.Gam, seg.CA, seg.CG):
                a.setflags(write=False)
        return seg

    @cached_property
    def _segments(self) -> dict[tuple[float, int], Segments]:
        return {}

    def actuate(self, u: float | FloatArray) -> float | FloatArray:
        """Effective input for a commanded action ``u``."""
        return self.actuation(u)

    def with_mismatch(self, q: float, r: float) -> Plant:
        """The plant that differs from this model by ``q`` % less gain and ``r`` % less tau.

        Every non-zero pole ``p = -1/tau`` becomes ``-1/(tau (1 - r/100))`` and the
        high-frequency gain is multiplied by ``1 - q/100``: for ``K / (s (s + 1/tau))``
        this is the paper's ``q % dK`` and ``r % dtau`` (docs/design.md, finding 3).

        >>> p = Plant.from_tf([6.3], [1.0, 17.7, 0.0]).with_mismatch(20, 0)
        >>> [round(float(c), 3) for c in p.tf_coefficients()[0]]
        [5.04]
        """
        if not 0 <= q < 100:
            raise ValueError("q: must be in [0, 100) percent")
        if not 0 <= r < 100:
            raise ValueError("r: must be in [0, 100) percent")
        num, den = self.tf_coefficients()
        poles = np.roots(den)
        zeros = np.roots(num) if len(num) > 1 else np.array([])
        gain = num[0] * (1 - q / 100)
        scale = 1.0 / (1 - r / 100)
        new_poles = np.where(np.abs(poles) > 1e-12, poles * scale, 0.0)
        new_den = np.real(np.poly(new_poles))
        new_num = gain * np.real(np.poly(zeros)) if len(zeros) else np.array([gain])
        return Plant(tuple(new_num), tuple(new_den), self.actuation)

    def tf_coefficients(self) -> tuple[FloatArray, FloatArray]:
        """Numerator and denominator, normalised to a monic denominator."""
        num = np.asarray(self.num, dtype=float)
        den = np.asarray(self.den, dtype=float)
        return num / den[0], den / den[0]
