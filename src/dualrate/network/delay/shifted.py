"""Base of the shifted laws: ``tau = eta + X``, ``X >= 0`` random, truncated at ``max``."""

from __future__ import annotations

import math
from abc import abstractmethod

import numpy as np
import numpy.typing as npt

from dualrate.network.delay.base import DelayLaw


class ShiftedLaw(DelayLaw):
    """A constant ``eta`` plus a non-negative random part, truncated at ``max``.

    Sampled exactly by the inverse CDF of the random part on ``[0, max - eta]``. A member
    is a frozen dataclass with the fields ``eta`` and ``max`` (s), which calls
    :meth:`_check_shift` after checking its own parameters.
    """

    eta: float
    max: float

    def _check_shift(self) -> None:
        if not self.eta >= 0:
            raise ValueError("eta: must be non-negative")
        if not self.max > self.eta:
            raise ValueError("max: must exceed eta")

    @abstractmethod
    def _random_cdf(self, x: float) -> float:
        """CDF of the random part at ``x`` (s)."""

    @abstractmethod
    def _random_ppf(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Inverse CDF of the random part at the probabilities ``u``, s."""

    draws_uniform = True

    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        return self.from_uniform(rng.random(n))

    def from_uniform(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """The inverse CDF of the law truncated at ``max``, at ``u``."""
        top = self._random_cdf(self.max - self.eta) if math.isfinite(self.max) else 1.0
        return self.eta + self._random_ppf(u * top)

    @property
    def upper(self) -> float:
        return self.max

    @property
    def lower(self) -> float:
        return self.eta
