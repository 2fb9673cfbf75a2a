"""Constant delay."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dualrate.network.delay.base import DelayLaw


@dataclass(frozen=True)
class Constant(DelayLaw):
    """Every round trip takes ``value`` seconds.

    >>> Constant(0.05).sample(np.random.default_rng(0), 2).tolist()
    [0.05, 0.05]
    """

    value: float
    name = "constant"

    def __post_init__(self) -> None:
        if not self.value >= 0:
            raise ValueError("value: must be non-negative")

    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        return np.full(n, float(self.value))

    @property
    def mode(self) -> float:
        return self.value

    @property
    def upper(self) -> float:
        return self.value

    @property
    def lower(self) -> float:
        return self.value
