"""The plant as the local side sees it: a small interface, and a simulated real-time plant.

:class:`PlantIO` is all the local loop needs: ``read(now)`` samples output and state,
``write(u, now)`` commands an action from now on. A hardware driver implements the same
two methods (it may ignore ``now``). :class:`SimulatedPlant` integrates the scenario's
plant exactly between actuation changes (ZOH over the real intervals, through the matrix
exponential of the augmented system) and applies the actuator nonlinearities.

Examples
--------
>>> from dualrate.plant import Plant
>>> p = SimulatedPlant(Plant.from_tf([6.3], [1.0, 17.7, 0.0]))
>>> p.write(0.5, 0.0)
>>> y, x = p.read(0.1)
>>> round(y, 6) == round(float(p.plant.discretise(0.1).step(np.zeros(2), 0.5)[0]), 6)
True
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from dualrate.plant import FloatArray, Plant


def expm_small(M: FloatArray) -> FloatArray:
    """Matrix exponential of a small matrix by scaling, Taylor series and squaring.

    For the plants here (2-3 states) this is some 50 times faster than
    :func:`scipy.linalg.expm` and agrees with it to round-off: the scaled matrix has norm
    below 1/2, where 12 Taylor terms leave a remainder under ``1e-17``.

    >>> import scipy.linalg
    >>> M = np.array([[0.0, 1.0], [0.0, -17.7]]) * 0.1037
    >>> bool(np.allclose(expm_small(M), scipy.linalg.expm(M), rtol=1e-13, atol=1e-15))
    True
    """
    norm = float(np.abs(M).sum(axis=1).max())
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    A = M / (2.0**s)
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for i in range(1, 13):
        term = term @ A / i
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


class PlantIOError(Exception):
    """A read or write at the plant side failed; ``kind`` says how.

    ``kind`` is one of ``"timeout"`` (no answer within the deadline), ``"status"`` (the
    device answered with a bad status), ``"disconnected"`` (the link to the device is gone)
    or ``"error"`` (anything else). The local loop catches it, applies the fail-safe action
    and counts the fault by kind; it never escapes the loop.

    >>> str(PlantIOError("timeout", "read took 31 ms"))
    'timeout: read took 31 ms'
    """

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(f"{kind}: {message}")


class PlantIO(Protocol):
    """What the local loop drives: a sensor and an actuator. Times are scenario seconds.

    A driver raises :class:`PlantIOError` when a read or write fails. Drivers that hold a
    connection may also have ``open()`` (connect; raise :class:`PlantIOError` when the device
    cannot be reached) and ``close()``; the local calls them when present.
    """

    def read(self, now: float) -> tuple[float, tuple[float, ...]]:
        """Output ``y`` and sensed state ``x`` at ``now``."""
        ...

    def write(self, u: float, now: float) -> None:
        """Command action ``u`` (c.a.u.) from ``now`` on."""
        ...


class SimulatedPlant:
    """A plant integrated exactly over the real intervals between actuations.

    Parameters
    ----------
    plant : Plant
        The real plant (with its actuator nonlinearities and any mismatch).

    Attributes
    ----------
    events : list of (float, float)
        ``(now, u)`` of every :meth:`write`, in order: enough to rebuild the trajectory.
    """

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        ss = plant.ss
        A, B = np.asarray(ss.A, dtype=float), np.asarray(ss.B, dtype=float)
        n = A.shape[0]
        self._aug = np.zeros((n + 1, n + 1))
        self._aug[:n, :n] = A
        self._aug[:n, n:] = B
        self._n = n
        self.C = np.asarray(ss.C, dtype=float)[0]
        self.x: FloatArray = np.zeros(n)
        self.now = 0.0
        self.u = 0.0
        self._v = float(plant.actuate(0.0))
        self.events: list[tuple[float, float]] = []
        self._pending: list[tuple[float, float]] = []
        self._cache: dict[int, tuple[FloatArray, FloatArray]] = {}

    def _zoh(self, dt: float) -> tuple[FloatArray, FloatArray]:
        key = round(dt * 1e9)  # exact to the nanosecond; periodic intervals hit the cache
        hit = self._cache.get(key)
        if hit is None:
            E = expm_small(self._aug * (key * 1e-9))
            hit = (E[: self._n, : self._n].copy(), E[: self._n, self._n].copy())
            if len(self._cache) < 4096:
                self._cache[key] = hit
        return hit

    def _integrate(self, now: float) -> None:
        dt = now - self.now
        if dt > 0:
            Ad, Bd = self._zoh(dt)
            self.x = Ad @ self.x + Bd * self._v
            self.now = now

    def advance(self, now: float) -> None:
        """Integrate up to ``now`` through the actions written so far (past ``now``: no-op)."""
        for t, v in self._pending:
            self._integrate(t)
            self._v = v
        self._pending.clear()
        self._integrate(now)

    def read(self, now: float) -> tuple[float, tuple[float, ...]]:
        """Output and state at ``now``."""
        self.advance(now)
        return float(self.C @ self.x), tuple(float(v) for v in self.x)

    def write(self, u: float, now: float) -> None:
        """Apply ``u`` from ``now`` on (through the actuator nonlinearities).

        Only records the change, so that it takes effect at once; the integration runs at
        the next :meth:`read` (the trajectory is the same).
        """
        self.u = float(u)
        self.events.append((now, self.u))
        self._pending.append((now, float(self.plant.actuate(self.u))))


def trajectory(
    plant: Plant, events: Sequence[tuple[float, float]], times: Sequence[float] | FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Output and commanded action at ``times`` for a plant at rest driven by ``events``.

    The same exact integration as :class:`SimulatedPlant`, on a grid: ``u[i]`` is the
    action in force just after ``times[i]``, ``y[i]`` the output at ``times[i]``.
    """
    sim = SimulatedPlant(plant)
    ts = np.asarray(times, dtype=float)
    y = np.empty(len(ts))
    u = np.empty(len(ts))
    e = 0
    for i, t in enumerate(ts):
        while e < len(events) and events[e][0] <= t:
            sim.write(events[e][1], events[e][0])
            e += 1
        y[i] = sim.read(float(t))[0]
        u[i] = sim.u
    return y, u


def write_trajectory_csv(
    path: str | Path,
    plant: Plant,
    reference: Callable[[float], float],
    events: Sequence[tuple[float, float]],
    times: FloatArray,
) -> None:
    """``t,r,y,u`` at ``times`` (the ``--fine-log`` format), by :func:`trajectory`."""
    y, u = trajectory(plant, events, times)
    r = np.array([reference(float(v)) for v in times])
    with open(path, "w") as f:
        f.write("t,r,y,u\n")
        for row in zip(times, r, y, u, strict=True):
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")
