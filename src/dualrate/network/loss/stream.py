"""Streaming loss decisions: one packet at a time, for a live relay.

A :class:`LossStream` is the per-packet form of a :class:`~dualrate.network.loss.base.LossModel`:
``lost(rng)`` decides the next packet and keeps whatever state the model needs (the run of
consecutive losses for the cap, the channel state of a Gilbert-Elliott model). Drawing ``n``
packets from a fresh stream gives exactly ``model.sample(rng, n)`` for the same generator state,
so a relay reproduces the loss pattern of a simulated realisation with the same seed.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class LossStream(ABC):
    """Per-packet loss decisions with at most ``max_consecutive`` losses in a row.

    Parameters
    ----------
    max_consecutive : int or None
        Cap on consecutive losses (the paper's M); ``None`` for no cap.
    """

    def __init__(self, max_consecutive: int | None) -> None:
        self.max_consecutive = max_consecutive
        self.run = 0  # consecutive losses so far

    @abstractmethod
    def _draw(self, rng: np.random.Generator) -> bool:
        """The model's uncapped decision for the next packet (advances its state)."""

    def lost(self, rng: np.random.Generator) -> bool:
        """Whether the next packet is lost, with the cap applied."""
        out = self._draw(rng)
        if out and self.max_consecutive is not None and self.run >= self.max_consecutive:
            out = False
        self.run = self.run + 1 if out else 0
        return out
