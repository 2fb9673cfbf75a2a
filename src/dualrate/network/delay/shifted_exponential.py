"""Shifted (generalised) exponential delay (paper 2.2): ``tau = eta + Exp(phi)``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dualrate.network.delay.base import DelayLaw


@dataclass(frozen=True)
class ShiftedExponential(DelayLaw):
    """Density ``exp(-(tau - eta)/phi) / phi`` for ``tau >= eta``, truncated at ``max``.

    Attributes
    ----------
    eta : float
        Constant part (the minimum), s.
    phi : float
        Scale of the random part, s; ``E[tau] = eta + phi`` before truncation.
    max : float
        Truncation, s (``inf`` for none); sampled exactly by the inverse CDF.

    >>> law = ShiftedExponential(eta=0.04, phi=0.01, max=0.08)
    >>> x = law.sample(np.random.default_rng(0), 1000)
    >>> bool(x.min() >= 0.04 and x.max() <= 0.08)
    True
    """

    eta: float
    phi: float
    max: float = math.inf
    name = "shifted-exponential"

    def __post_init__(self) -> None:
        if not self.eta >= 0:
            raise ValueError("eta: must be non-negative")
        if not self.phi > 0:
            raise ValueError("phi: must be positive")
        if not self.max > self.eta:
            raise ValueError("max: must exceed eta")

    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        top = 1.0 - math.exp(-(self.max - self.eta) / self.phi) if math.isfinite(self.max) else 1.0
        u = rng.random(n) * top
        return self.eta - self.phi * np.log1p(-u)

    @property
    def mode(self) -> float:
        return self.eta

    @property
    def upper(self) -> float:
        return self.max

    @property
    def lower(self) -> float:
        return self.eta
