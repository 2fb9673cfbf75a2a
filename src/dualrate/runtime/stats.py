"""Small helpers for the runtime's figures: percentiles in milliseconds."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def percentiles_ms(values_s: Sequence[float], qs: Sequence[int] = (50, 99)) -> dict[str, float]:
    """``{"p50": .., "p99": .., "max": .., "n": ..}`` of durations given in seconds, in ms.

    >>> percentiles_ms([0.001, 0.002, 0.003])["max"]
    3.0
    """
    a = np.asarray(values_s, dtype=float)
    if len(a) == 0:
        return {**{f"p{q}": float("nan") for q in qs}, "max": float("nan"), "n": 0}
    out = {f"p{q}": round(float(np.percentile(a, q)) * 1e3, 4) for q in qs}
    out["max"] = round(float(a.max()) * 1e3, 4)
    out["n"] = len(a)
    return out
