"""Reference signals ``r(t)``: filtered steps, a table from CSV, and sinusoids.

>>> r = FilteredSteps(times=(0.0,), levels=(1.0,), filter_tau=0.5, order=1)
>>> round(r(0.5), 4)
0.6321
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualrate.errors import InputError, read_text

_SETTLED = 700.0
"""Filter time constants past which a step has settled: ``1 - (1 + a) e^-a`` is exactly 1.0
in double precision well before ``a = 700``, and clamping there keeps a tiny ``filter_tau``
from making ``inf * 0``."""


@dataclass(frozen=True)
class FilteredSteps:
    """Steps to ``levels[i]`` at ``times[i]`` (s) through a low-pass prefilter.

    ``order`` 1: ``1/(tau s + 1)``; ``order`` 2: ``1/(tau s + 1)^2`` (no kink at the step).
    The filter is evaluated in closed form, so ``r(t)`` is exact at any instant.
    """

    times: tuple[float, ...]
    levels: tuple[float, ...]
    filter_tau: float
    order: int = 2

    def __post_init__(self) -> None:
        if len(self.times) != len(self.levels) or not self.times:
            raise ValueError("levels: one level per step time is needed")
        if any(b < a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times: must be non-decreasing")
        if not self.filter_tau >= 0:
            raise ValueError("filter_tau: must be non-negative")
        if self.order not in (1, 2):
            raise ValueError("order: must be 1 or 2")

    def __call__(self, t: float) -> float:
        out, prev = 0.0, 0.0
        for ti, lv in zip(self.times, self.levels, strict=True):
            if t < ti:
                break
            s = t - ti
            if self.filter_tau == 0:
                g = 1.0
            else:
                a = min(s, _SETTLED * self.filter_tau) / self.filter_tau
                g = 1 - math.exp(-a) if self.order == 1 else 1 - (1 + a) * math.exp(-a)
            out += (lv - prev) * g
            prev = lv
        return out

    def sample(self, ts: np.ndarray) -> np.ndarray:
        """``r`` at every instant of ``ts`` (same closed form, vectorised)."""
        out = np.zeros_like(ts, dtype=float)
        prev = 0.0
        for ti, lv in zip(self.times, self.levels, strict=True):
            s = np.maximum(ts - ti, 0.0)
            if self.filter_tau == 0:
                g = np.ones_like(s)
            else:
                a = np.minimum(s, _SETTLED * self.filter_tau) / self.filter_tau
                g = 1 - np.exp(-a) if self.order == 1 else 1 - (1 + a) * np.exp(-a)
            out += np.where(ts >= ti, (lv - prev) * g, 0.0)
            prev = lv
        return out


@dataclass(frozen=True)
class Sinusoid:
    """``offset + amplitude sin(2 pi f t + phase)`` after a start ramp of ``ramp`` s.

    The ramp weight ``t / ramp`` is held in ``[0, 1]``: before ``t = 0`` the reference is the
    offset.
    """

    amplitude: float
    frequency: float
    phase: float = 0.0
    offset: float = 0.0
    ramp: float = 0.0

    def __call__(self, t: float) -> float:
        w = min(1.0, max(0.0, t / self.ramp)) if self.ramp > 0 else 1.0
        return self.offset + w * self.amplitude * math.sin(
            2 * math.pi * self.frequency * t + self.phase
        )

    def sample(self, ts: np.ndarray) -> np.ndarray:
        """``r`` at every instant of ``ts``."""
        w = np.clip(ts / self.ramp, 0.0, 1.0) if self.ramp > 0 else 1.0
        phase = 2 * np.pi * self.frequency * ts + self.phase
        return self.offset + w * self.amplitude * np.sin(phase)


@dataclass(frozen=True)
class Table:
    """Piecewise-linear reference through ``(t, r)`` points; held outside their span."""

    t: tuple[float, ...]
    r: tuple[float, ...]

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.t, self.r))

    def sample(self, ts: np.ndarray) -> np.ndarray:
        """``r`` at every instant of ``ts``."""
        return np.interp(ts, self.t, self.r)

    @classmethod
    def read_csv(cls, path: str | Path) -> Table:
        """Read columns ``t,r`` (UTF-8, a byte-order mark allowed); :class:`InputError` on bad
        content."""
        name = str(path)
        rows = list(csv.DictReader(io.StringIO(read_text(path), newline="")))
        header = rows[0].keys() if rows else []
        for col in ("t", "r"):
            if col not in header:
                raise InputError(name, col, "missing column")
        ts: list[float] = []
        rs: list[float] = []
        for i, row in enumerate(rows, start=2):
            for col, dest in (("t", ts), ("r", rs)):
                try:
                    v = float(row[col])
                except (TypeError, ValueError):
                    raise InputError(name, col, f"line {i}: not a number") from None
                if not math.isfinite(v):
                    raise InputError(name, col, f"line {i}: not a finite number")
                dest.append(v)
        if any(b <= a for a, b in zip(ts, ts[1:], strict=False)):
            raise InputError(name, "t", "must be strictly increasing")
        return cls(tuple(ts), tuple(rs))


def sample(reference: Callable[[float], float], times: Sequence[float] | np.ndarray) -> np.ndarray:
    """``r`` at each of ``times``; vectorised for the built-in references.

    >>> sample(FilteredSteps((0.0,), (1.0,), 0.5, 1), [0.0, 0.5]).round(4).tolist()
    [0.0, 0.6321]
    """
    ts = np.asarray(times, dtype=float)
    vec = getattr(reference, "sample", None)
    if vec is not None:
        return np.asarray(vec(ts), dtype=float)
    return np.array([reference(float(t)) for t in ts], dtype=float)


class PeriodSamples:
    """``r(k NT)`` of a reference by period ``k``, remembered: a remote controller asks for
    ``r_k .. r_{k+H}`` every period, so each value is computed once.

    The values are shared by every instance in the process for the same reference object
    and ``NT`` (the simulations of one scenario all sample the same reference): at most
    ``keep`` values of a reference are kept (then they are forgotten together).

    >>> s = PeriodSamples(0.2, keep=8)
    >>> s.at(lambda t: 10 * t, 3)
    6.000000000000001
    """

    def __init__(self, NT: float, keep: int = 4096) -> None:
        self.NT = NT
        self.keep = keep
        self._of: Callable[[float], float] | None = None
        self._values: dict[int, float] = {}

    def _store(self, reference: Callable[[float], float]) -> dict[int, float]:
        key = (id(reference), self.NT)
        hit = _SHARED.get(key)
        if hit is None or hit[0] is not reference:
            if len(_SHARED) >= _SHARED_MAX:
                _SHARED.clear()
            hit = _SHARED[key] = (reference, {})
        self._of, self._values = reference, hit[1]
        return hit[1]

    def at(self, reference: Callable[[float], float], k: int) -> float:
        """``reference(k NT)``."""
        return self.window(reference, k, 1)[0]

    def window(self, reference: Callable[[float], float], k: int, n: int) -> list[float]:
        """``reference(i NT)`` for ``i = k .. k + n - 1``.

        >>> PeriodSamples(0.5, keep=8).window(lambda t: t, 2, 3)
        [1.0, 1.5, 2.0]
        """
        values = self._values if reference is self._of else self._store(reference)
        out = []
        for i in range(k, k + n):
            r = values.get(i)
            if r is None:
                if len(values) > self.keep:
                    values.clear()
                r = values[i] = reference(i * self.NT)
            out.append(r)
        return out


_SHARED: dict[tuple[int, float], tuple[Callable[[float], float], dict[int, float]]] = {}
"""The values of :class:`PeriodSamples` by ``(id(reference), NT)``, with the reference (kept
alive, so that its id is not reused while the entry lives)."""
_SHARED_MAX = 16
