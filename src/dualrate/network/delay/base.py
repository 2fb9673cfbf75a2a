"""Base class of the round-trip delay laws."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import numpy.typing as npt


class DelayLaw(ABC):
    """A distribution of the round-trip delay tau (s), optionally truncated above at ``max``."""

    name: str = ""

    @abstractmethod
    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.float64]:
        """``n`` independent delays in seconds."""

    draws_uniform: bool = False
    """Whether :meth:`sample` is :meth:`from_uniform` of ``rng.random(n)``: then the batch
    engine draws the uniforms of many runs at once (:mod:`dualrate.simulate.batch.pcg`)."""

    def from_uniform(self, u: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """The delays :meth:`sample` makes of the uniform draws ``u`` (any shape), for a law
        that :attr:`draws_uniform`."""
        raise NotImplementedError(f"{type(self).__name__}: does not draw from uniforms")

    @property
    @abstractmethod
    def mode(self) -> float:
        """Most likely delay, s (used by the DD prediction, 3.19)."""

    @property
    @abstractmethod
    def upper(self) -> float:
        """Largest delay the law can produce, s (``inf`` if unbounded)."""

    @property
    @abstractmethod
    def lower(self) -> float:
        """Smallest delay the law can produce, s."""
