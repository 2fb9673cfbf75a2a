"""Shifted gamma delay: ``tau = eta + Gamma(shape, scale)`` (the paper's [19])."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dualrate.network.delay.base import DelayLaw


@dataclass(frozen=True)
class ShiftedGamma(DelayLaw):
    """A constant plus a gamma variable, truncated at ``max``.

    Attributes
    ----------
    eta : float
        Constant part, s.
    shape : float
        Gamma shape (dimensionless).
    scale : float
        Gamma scale, s.
    max : float
        Truncation, s (``inf`` for none).

    >>> law = ShiftedGamma(eta=0.04, shape=2.0, scale=0.005, max=0.08)
    >>> round(law.mode, 3)
    0.045
    """

    eta: float
    shape: float
    scale: float
    max: float = math.inf
    name = "shifted-gamma"

    def __post_init__(self) -> None:
        if not self.eta >= 0:
            raise ValueError("eta: must be non-negative")
        if not self.shape > 0:
            raise ValueError("shape: must be positive")
        if not self.scale > 0:
            raise ValueError("scale: must be positive")
        if not self.max > self.eta:
            raise ValueError("max: must exceed eta")

    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        from scipy import stats  # imported here: scipy.stats takes ~1 s to import

        dist = stats.gamma(self.shape, scale=self.scale)
        top = float(dist.cdf(self.max - self.eta)) if math.isfinite(self.max) else 1.0
        u = rng.random(n) * top
        return self.eta + np.asarray(dist.ppf(u), dtype=float)

    @property
    def mode(self) -> float:
        return self.eta + max(self.shape - 1.0, 0.0) * self.scale

    @property
    def upper(self) -> float:
        return self.max

    @property
    def lower(self) -> float:
        return self.eta
