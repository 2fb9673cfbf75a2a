"""Base class of the per-link loss models."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import numpy.typing as npt

from dualrate.network.loss.stream import LossStream


class LossModel(ABC):
    """Draws a loss pattern for one link: ``True`` where the packet of period k is lost."""

    @abstractmethod
    def sample(self, rng: np.random.Generator, n: int) -> npt.NDArray[np.bool_]:
        """Loss flags for ``n`` consecutive periods."""

    def stream(self) -> LossStream:
        """A per-packet form of the model; ``n`` draws equal ``sample(rng, n)``."""
        raise NotImplementedError(f"{type(self).__name__} has no streaming form")


def cap_runs(lost: npt.NDArray[np.bool_], cap: int | None) -> npt.NDArray[np.bool_]:
    """Force a delivery after ``cap`` consecutive losses (``None``: no cap).

    >>> cap_runs(np.array([1, 1, 1, 1, 0, 1], dtype=bool), 2).astype(int).tolist()
    [1, 1, 0, 1, 0, 1]
    """
    if cap is None:
        return lost
    out = lost.copy()
    run = 0
    for i, v in enumerate(out):
        if v and run >= cap:
            out[i] = False
        run = run + 1 if out[i] else 0
    return out
