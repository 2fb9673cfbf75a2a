"""Uniform delay on ``[low, high]``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dualrate.network.delay.base import DelayLaw


@dataclass(frozen=True)
class Uniform(DelayLaw):
    """Uniform on ``[low, high]`` seconds; its mode is taken as the midpoint.

    >>> Uniform(0.04, 0.08).mode
    0.06
    """

    low: float
    high: float
    name = "uniform"

    def __post_init__(self) -> None:
        if not 0 <= self.low <= self.high:
            raise ValueError("low: need 0 <= low <= high")

    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        return rng.uniform(self.low, self.high, n)

    @property
    def mode(self) -> float:
        return round(0.5 * (self.low + self.high), 12)

    @property
    def upper(self) -> float:
        return self.high

    @property
    def lower(self) -> float:
        return self.low
