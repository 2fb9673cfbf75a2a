"""Fast-rate PD controller at period T (paper 3.8-3.9 and 3.11-3.12).

``u_PD,j = K (1 + Td/T) ubar_j - K (Td/T) ubar_{j-1}``, where ``ubar`` is the held PI
signal of the rate converter. Within one sensor period ``ubar_j = u_PI,k`` for every
slot ``j``, and ``ubar_{-1} = u_PI,k-1``: slot 0 carries the derivative kick and the
later slots reduce to ``K u_PI,k``.

>>> pd = PD(Kp=12.0, Td=0.01, T=0.1)
>>> [round(a, 6) for a in fast_actions(pd, 1.0, 0.5, N=2)]
[12.6, 12.0]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

PDKind = Literal["di", "dd"]
"""The actuator's fast PD: delay-independent (3.11-3.13) or delay-dependent (3.8-3.10)."""


@dataclass(frozen=True)
class PD:
    """The PD law with gains ``Kp`` (K_PD), ``Td`` (s) at the fast period ``T`` (s)."""

    Kp: float
    Td: float
    T: float
    _now: float = field(init=False, repr=False, compare=False)
    _before: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.T > 0:
            raise ValueError("T: must be positive")
        if not self.Td >= 0:
            raise ValueError("Td: must be non-negative")
        # K (1 + Td/T) and K Td/T: the products the law is evaluated with, from the left.
        d = self.Td / self.T
        object.__setattr__(self, "_now", self.Kp * (1.0 + d))
        object.__setattr__(self, "_before", self.Kp * d)

    def action(self, ubar: float, ubar_prev: float) -> float:
        """One PD action from the held PI signal now and one fast period before."""
        return self._now * ubar - self._before * ubar_prev

    def slot(self, j: int, u_pi: float, u_pi_prev: float) -> float:
        """Action of fast slot ``j`` of a sensor period whose PI action is ``u_pi``."""
        return self.action(u_pi, u_pi_prev if j == 0 else u_pi)


def fast_actions(pd: PD, u_pi: float, u_pi_prev: float, N: int) -> list[float]:
    """The N actions of one sensor period (3.9 or 3.12 iterated N times)."""
    return [pd.slot(j, u_pi, u_pi_prev) for j in range(N)]
