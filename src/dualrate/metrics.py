"""Cost indexes of the paper (4.3-4.10) and classic step-response figures.

The paper's indexes compare a response with a reference response (nominal) and scale
by a worst case: ``J = 100 - 100 E / E_worst`` (J1, J3 from accumulated errors; J2, J4
from overshoot deviations). They are written here once, as general relative indexes.

Examples
--------
>>> import numpy as np
>>> y_nom = np.array([0.0, 1.0, 1.2, 1.0])
>>> y = np.array([0.0, 1.1, 1.3, 1.0])
>>> round(accumulated_error(y, y_nom), 6)
0.2
>>> round(overshoot_deviation(y, y_nom), 6)
0.1
>>> relative_index(0.05, 0.2)
75.0
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike


def accumulated_error(y: ArrayLike, y_ref: ArrayLike) -> float:
    """``E = sum_Gamma |y - y_ref|`` over all samples (4.3, 4.7)."""
    a, b = np.asarray(y, dtype=float), np.asarray(y_ref, dtype=float)
    if a.shape != b.shape:
        raise ValueError("y: shape differs from the reference response")
    return float(np.sum(np.abs(a - b)))


def overshoot_deviation(y: ArrayLike, y_ref: ArrayLike) -> float:
    """``O = max(|max y - max y_ref|, |min y - min y_ref|)`` (4.5, 4.9)."""
    a, b = np.asarray(y, dtype=float), np.asarray(y_ref, dtype=float)
    if a.shape != b.shape:
        raise ValueError("y: shape differs from the reference response")
    return float(max(abs(a.max() - b.max()), abs(a.min() - b.min())))


def relative_index(value: float, worst: float) -> float:
    """``100 - 100 value / worst`` in % (4.4, 4.6, 4.8, 4.10); NaN if ``worst`` is 0."""
    if worst == 0:
        return float("nan")
    return round(100.0 - 100.0 * value / worst, 10) + 0.0


def iae(y: ArrayLike, r: ArrayLike, dt: float) -> float:
    """Integral of the absolute tracking error ``int |r - y| dt`` (plant units x s)."""
    return float(np.sum(np.abs(np.asarray(r, dtype=float) - np.asarray(y, dtype=float))) * dt)


def overshoot_pct(y: ArrayLike, r: ArrayLike) -> float:
    """Largest excursion of ``y`` beyond the reference's range, in % of the reference's span.

    For a single step from 0 this is the classic overshoot.

    >>> overshoot_pct([0.0, 1.05, 1.0], [0.0, 1.0, 1.0])
    5.0
    """
    a, b = np.asarray(y, dtype=float), np.asarray(r, dtype=float)
    span = float(b.max() - b.min())
    if span == 0:
        return 0.0
    over = max(a.max() - b.max(), b.min() - a.min(), 0.0)
    return round(100.0 * float(over) / span, 12)


def settling_time(
    t: ArrayLike,
    y: ArrayLike,
    step_times: Sequence[float],
    levels: Sequence[float],
    band: float = 0.02,
) -> float:
    """Longest time any step takes to enter and stay within ``band`` of its level.

    Each step ``i`` runs from ``step_times[i]`` to the next step (or the end). The band is
    ``band`` times the step's size. A step that never settles gives ``inf``.

    >>> t = np.arange(0, 5, 1.0)
    >>> settling_time(t, [0.0, 0.5, 0.99, 1.0, 1.0], [0.0], [1.0])
    2.0
    """
    ts, ys = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    worst = 0.0
    prev = 0.0
    bounds = list(step_times[1:]) + [np.inf]
    for t0, t1, lv in zip(step_times, bounds, levels, strict=True):
        size = abs(lv - prev)
        prev = lv
        if size == 0:
            continue
        sel = (ts >= t0) & (ts < t1)
        if not sel.any():
            continue
        outside = np.abs(ys[sel] - lv) > band * size
        idx = np.nonzero(outside)[0]
        if len(idx) == 0:
            settle = 0.0
        elif idx[-1] == sel.sum() - 1:
            return float("inf")
        else:
            settle = float(ts[sel][idx[-1] + 1] - t0)
        worst = max(worst, settle)
    return worst
