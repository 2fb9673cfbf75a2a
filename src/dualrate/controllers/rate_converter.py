"""Rate converter ``[H_NT]^T = (1 - z^-N) / (1 - z^-1)`` (paper 3.6-3.7).

It expands the slow PI signal (3.6b) and holds each value over the N fast periods of
its sensor period: a zero-order hold from NT to T.

>>> hold([1.0, 2.0], 2)
[1.0, 1.0, 2.0, 2.0]
"""

from __future__ import annotations

from collections.abc import Sequence


def hold(u_slow: Sequence[float], N: int) -> list[float]:
    """Fast-rate signal ``ubar_{kN+j} = u_k``, ``j = 0..N-1``."""
    if N < 1:
        raise ValueError("N: must be a positive integer")
    return [float(u) for u in u_slow for _ in range(N)]
