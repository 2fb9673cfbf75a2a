"""Slow-rate PI controller at period NT (paper 3.3-3.5), with ``K_PI = 1``.

``u_k = u_{k-1} + e_k - (1 - NT/Ti) e_{k-1}``, ``e_k = r_k - y_k``.

Examples
--------
>>> pi = PI(NT=0.2, Ti=3.5)
>>> round(pi.update(0.0, 0.0, 1.0, 0.0), 6)
1.0
>>> round(pi.update(1.0, 1.0, 1.0, 0.5), 6)     # 1 + 0.5 - (1 - 0.2/3.5) * 1
0.557143
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PI:
    """The slow-rate PI law (3.5).

    Attributes
    ----------
    NT : float
        Sensor period, seconds.
    Ti : float
        Integral time, seconds.
    """

    NT: float
    Ti: float

    def __post_init__(self) -> None:
        if not self.NT > 0:
            raise ValueError("NT: must be positive")
        if not self.Ti > 0:
            raise ValueError("Ti: must be positive")

    @property
    def alpha(self) -> float:
        """The zero of (3.3): ``1 - NT/Ti``."""
        return 1.0 - self.NT / self.Ti

    def update(self, u_prev: float, e_prev: float, r: float, y: float) -> float:
        """PI action ``u_k`` from ``u_{k-1}``, ``e_{k-1}``, ``r_k`` and ``y_k``."""
        return u_prev + (r - y) - self.alpha * e_prev
