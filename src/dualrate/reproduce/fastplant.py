"""A :class:`~dualrate.plant.Plant` for studies that run the same plant many times.

It computes each ZOH discretisation once (the reference simulator and the prediction
stage discretise the plant and the model at the start of every run), and it applies a
pure saturation to a scalar without numpy. Neither changes a number: the discretisation
is the same call, and ``min(max(u, -s), s)`` is what ``numpy.clip`` returns for a float.

>>> from dualrate.plant import Plant
>>> p = CachedPlant.of(Plant.from_tf([6.3], [1.0, 17.7, 0.0], saturation=1.0))
>>> p.discretise(0.1) is p.discretise(0.1)
True
>>> p.actuate(1.5), p.actuate(-0.25)
(1.0, -0.25)
"""

from __future__ import annotations

from typing import Any

from dualrate.plant import Discrete, FloatArray, Plant


class CachedPlant(Plant):
    """:class:`Plant` with remembered discretisations and a fast scalar saturation."""

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "_discrete", {})

    @classmethod
    def of(cls, plant: Plant) -> CachedPlant:
        """The same plant and actuator."""
        return cls(plant.sys, plant.actuation)

    def discretise(self, dt: float) -> Discrete:
        cache: dict[float, Discrete] = self._discrete  # type: ignore[attr-defined]
        d = cache.get(dt)
        if d is None:
            d = cache[dt] = super().discretise(dt)
        return d

    def actuate(self, u: float | FloatArray) -> Any:
        a = self.actuation
        if isinstance(u, float) and not a.dead_zone:
            s = a.saturation
            return float(u) if s is None else float(min(max(u, -s), s))
        return super().actuate(u)
