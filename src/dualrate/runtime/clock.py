"""Clocks of the runtime: the monotonic wall clock, scaled to scenario time.

With a time scale ``F`` every period and delay lasts ``F`` times its scenario length in
wall-clock time; the controller and plant math stay in scenario time. A
:class:`ScaledClock` converts between the two around a start instant; the wall clock is
injectable so that the conversions are testable without sleeping.

>>> c = ScaledClock(scale=0.5, start=100.0, mono=lambda: 101.0)
>>> c.now()          # 1 s of wall time is 2 s of scenario time
2.0
>>> c.deadline(3.0)  # scenario t = 3 s happens at wall 101.5
101.5
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class ScaledClock:
    """Scenario time ``(mono() - start) / scale``.

    Attributes
    ----------
    scale : float
        Wall seconds per scenario second (``--time-scale``), > 0.
    start : float
        Wall (monotonic) instant of scenario time 0, s.
    mono : callable
        The wall clock, ``time.monotonic`` by default.
    """

    scale: float = 1.0
    start: float = 0.0
    mono: Callable[[], float] = field(default=time.monotonic)

    def __post_init__(self) -> None:
        if not self.scale > 0:
            raise ValueError("time_scale: must be positive")

    def now(self) -> float:
        """Current scenario time, s."""
        return (self.mono() - self.start) / self.scale

    def deadline(self, ts: float) -> float:
        """Wall instant of scenario time ``ts``."""
        return self.start + ts * self.scale

    def to_scenario(self, wall: float) -> float:
        """Scenario time of a wall instant."""
        return (wall - self.start) / self.scale
