"""A delay law scaled by a constant factor: the law of ``factor * tau``.

The relay uses it to split a round-trip law across the two links: with ``factor = f`` on the
lr link and ``1 - f`` on the rl link, each link's delay is a scaled copy of the round-trip law,
so the sum of the two has the round trip's minimum, maximum and mean (see ``docs/relay.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dualrate.network.delay.base import DelayLaw


@dataclass(frozen=True)
class Scaled(DelayLaw):
    """``factor`` times a draw of ``law``.

    For a :class:`~dualrate.network.delay.ShiftedExponential` this is the shifted exponential
    with ``eta``, ``phi`` and ``max`` all multiplied by ``factor``.

    >>> from dualrate.network.delay import ShiftedExponential
    >>> half = Scaled(ShiftedExponential(eta=0.04, phi=0.01, max=0.08), 0.5)
    >>> half.lower, half.mode, half.upper
    (0.02, 0.02, 0.04)
    """

    law: DelayLaw
    factor: float

    def __post_init__(self) -> None:
        if not 0 <= self.factor <= 1:
            raise ValueError("factor: must be in [0, 1]")

    @property
    def name(self) -> str:  # type: ignore[override]
        return f"{self.law.name}*{self.factor:g}"

    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        return self.factor * self.law.sample(rng, n)

    @property
    def draws_uniform(self) -> bool:  # type: ignore[override]
        return self.law.draws_uniform

    def from_uniform(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return self.factor * self.law.from_uniform(u)

    @property
    def mode(self) -> float:
        return self.factor * self.law.mode

    @property
    def upper(self) -> float:
        return self.factor * self.law.upper

    @property
    def lower(self) -> float:
        return self.factor * self.law.lower
