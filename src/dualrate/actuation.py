"""The static actuator nonlinearity between the commanded and the effective plant input:
:class:`Actuation` (saturation, dead zone, compensation), on a float or on arrays of runs.

>>> a = Actuation(saturation=1.0, dead_zone=0.1)
>>> a(0.05), a(0.5), a(3.0)
(0.0, 0.4, 0.9)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
DeadZoneModel = Literal["shift", "cut"]


@dataclass(frozen=True)
class Actuation:
    """Static actuator nonlinearity between the commanded and the effective input.

    Attributes
    ----------
    saturation : float or None
        Symmetric saturation limit, in control action units (c.a.u.); ``None`` for none.
    dead_zone : float or None
        Half-width of the dead zone, c.a.u.; ``None`` for none.
    dead_zone_model : {"shift", "cut"}
        ``"shift"``: ``u - sign(u) dz`` outside the zone (a motor's static friction);
        ``"cut"``: ``u`` unchanged outside the zone.
    compensation : bool
        Dead-zone compensation in the actuator: a commanded ``u != 0`` is pre-shifted by
        ``sign(u) dz`` before the saturation, as practitioners do on such drives.
    """

    saturation: float | None = None
    dead_zone: float | None = None
    dead_zone_model: DeadZoneModel = "shift"
    compensation: bool = False

    def __post_init__(self) -> None:
        if self.saturation is not None and not self.saturation > 0:
            raise ValueError("saturation: must be positive")
        if self.dead_zone is not None and not self.dead_zone >= 0:
            raise ValueError("dead_zone: must be non-negative")
        if self.dead_zone_model not in ("shift", "cut"):
            raise ValueError("dead_zone_model: must be 'shift' or 'cut'")

    @property
    def is_linear(self) -> bool:
        """True when neither saturation nor dead zone is present."""
        return self.saturation is None and not self.dead_zone

    def __call__(self, u: float | FloatArray) -> float | FloatArray:
        """Effective plant input for a commanded ``u`` (scalar or array)."""
        if isinstance(u, float | int):
            return self.on_floats()(float(u))
        v = self.on_arrays()(u)
        if np.ndim(v) == 0:
            return float(v)
        return v

    def on_arrays(self) -> Callable[[FloatArray], FloatArray]:
        """The map of :meth:`__call__` on an array, as a function with the choices of this
        actuation made once (the batch engine's and the remote's hot path: a call costs the
        ufuncs only). Built once per actuation and remembered."""
        fn = _ARRAY_MAPS.get(self)
        if fn is None:
            fn = _ARRAY_MAPS[self] = _array_map(self)
        return fn

    def on_floats(self) -> Callable[[float], float]:
        """The map of :meth:`__call__` on one float, without numpy, as a function with the
        choices of this actuation made once (the reference simulator's and the prediction
        stage's hot path). Built once per actuation and remembered."""
        fn = _FLOAT_MAPS.get(self)
        if fn is None:
            fn = _FLOAT_MAPS[self] = _float_map(self)
        return fn


_ARRAY_MAPS: dict[Actuation, Callable[[FloatArray], FloatArray]] = {}
""":meth:`Actuation.on_arrays` by actuation (kept out of the instance, which is pickled)."""
_FLOAT_MAPS: dict[Actuation, Callable[[float], float]] = {}
""":meth:`Actuation.on_floats` by actuation."""


def _float_map(a: Actuation) -> Callable[[float], float]:
    dz = a.dead_zone or 0.0
    sat = a.saturation
    compensate = bool(a.compensation and dz)
    shift = a.dead_zone_model == "shift"
    copysign = math.copysign
    if not dz:
        if sat is None:
            return _identity
        low = -sat

        def saturated(v: float) -> float:
            # min(max(v, low), sat), written out (a quarter of its time): the same float for
            # every v, NaN and -0.0 included
            return low if v < low else (sat if v > sat else v)

        return saturated

    def effective(v: float) -> float:
        if compensate and v != 0.0:
            v = v + copysign(dz, v)
        if sat is not None:
            v = min(max(v, -sat), sat)
        if abs(v) <= dz:
            return 0.0
        if shift:
            v = v - copysign(dz, v)
        return v

    return effective


def _identity(v: float) -> float:
    return v


def _array_map(a: Actuation) -> Callable[[FloatArray], FloatArray]:
    dz = a.dead_zone or 0.0
    sat = a.saturation
    compensate = bool(a.compensation and dz)
    shift = a.dead_zone_model == "shift"
    minimum, maximum, sign, where, absolute = np.minimum, np.maximum, np.sign, np.where, np.abs

    def effective(u: FloatArray) -> FloatArray:
        v = np.asarray(u, dtype=float)
        if compensate:
            v = v + sign(v) * dz
        # minimum/maximum: np.clip's values at a fraction of its call overhead
        if sat is not None:
            v = minimum(maximum(v, -sat), sat)
        if dz:
            if shift:  # v - sign(v) dz outside, v - v = 0 inside
                v = v - minimum(maximum(v, -dz), dz)
            else:
                v = where(absolute(v) <= dz, 0.0, v)
        return v

    return effective
