"""Sensing at the local side: what a measurement carries and how the position is read.

A :class:`Sensor` says whether the measurement of period k carries the full sensed state
``x_k`` (``measures="state"``: the simulated sensing, paper 3.18) or the position only
(``measures="output"``: a real rig's encoder; the remote then estimates the state with a
:mod:`dualrate.estimation` member), and how the position is read: a Gaussian noise of
standard deviation ``noise_std`` is added to the true output and the sum is quantised to
the encoder's resolution ``quantum``.

The noise draws come from their own stream, :func:`sensor_noise`: child ``SENSOR_STREAM``
of ``SeedSequence(seed)``, beside the children 0, 1 and 2 that
:meth:`NetworkModel.realise <dualrate.network.NetworkModel.realise>` spawns for the lr
losses, the rl losses and the delays. Adding sensor noise to a run therefore changes
none of its network draws. :func:`sensor_noise_batch` gives the same numbers for many
seeds at once (R runs x periods), as :func:`dualrate.simulate.batch.realise_batch` does
for the network.

Integration (for a driver): draw ``z = sensor_noise(seed, n_periods)`` once; at ``k NT``
the local reads ``sensor.measure(y_k, z[k])`` for the measurement of period k, whether
or not that measurement is lost afterwards (the draw of period k is always ``z[k]``).

Examples
--------
>>> s = Sensor("output", quantum=0.001, noise_std=0.0005)
>>> round(s.measure(0.01234, 0.0), 9), round(s.measure(0.01234, 1.0), 9)
(0.012, 0.013)
>>> round(s.variance, 12)
3.33333e-07
>>> sensor_noise(1, 3).shape
(3,)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
Measures = Literal["state", "output"]

SENSOR_STREAM = 0x5E
"""Spawn key of the sensor-noise stream under ``SeedSequence(seed)``; the network uses
0, 1 and 2 (:meth:`NetworkModel.realise <dualrate.network.NetworkModel.realise>`)."""


@dataclass(frozen=True)
class Sensor:
    """The local side's sensor.

    Attributes
    ----------
    measures : {"state", "output"}
        ``"state"``: the measurement carries the sensed state ``x_k`` (the derivatives are
        exact: the simulation's idealisation); ``"output"``: it carries the position only
        and the remote estimates the state.
    quantum : float
        Encoder resolution, m; ``0`` for none.
    noise_std : float
        Standard deviation of the Gaussian position noise, m; ``0`` for none.
    """

    measures: Measures = "state"
    quantum: float = 0.0
    noise_std: float = 0.0

    def __post_init__(self) -> None:
        if self.measures not in ("state", "output"):
            raise ValueError("measures: must be 'state' or 'output'")
        for name in ("quantum", "noise_std"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{name}: must be a number")
            if not math.isfinite(v):
                raise ValueError(f"{name}: must be finite")
            if v < 0:
                raise ValueError(f"{name}: must be non-negative")

    @property
    def exact(self) -> bool:
        """True when the position is read with neither noise nor quantisation."""
        return self.quantum == 0 and self.noise_std == 0

    @property
    def variance(self) -> float:
        """Variance of the position error, m^2: ``noise_std^2 + quantum^2 / 12``.

        The quantisation error of a fine encoder is close to uniform on one count,
        independent of the Gaussian part; the Kalman filter takes the sum as ``R``.
        """
        return self.noise_std**2 + self.quantum**2 / 12.0

    @overload
    def measure(self, y: float, z: float) -> float: ...

    @overload
    def measure(self, y: FloatArray, z: FloatArray) -> FloatArray: ...

    def measure(self, y: float | FloatArray, z: float | FloatArray) -> float | FloatArray:
        """The measured position for a true output ``y`` (m) and a standard-normal draw ``z``.

        The noise is added first and the sum is then rounded to the nearest multiple of
        ``quantum`` (ties to even): the encoder counts the position the noisy shaft is at,
        so what the remote receives is always a whole number of counts. Arrays of ``y`` and
        ``z`` are read element by element with the same operations.

        >>> Sensor("output", quantum=0.5).measure(np.array([0.2, 0.3, -0.8]), np.zeros(3))
        array([ 0. ,  0.5, -1. ])
        """
        v = y + self.noise_std * z
        if self.quantum:
            v = self.quantum * np.rint(v / self.quantum)
        if np.ndim(v) == 0:
            return float(v)
        return np.asarray(v, dtype=float)


    def sample(
        self, y: float, x: tuple[float, ...], z: float
    ) -> tuple[float, tuple[float, ...]]:
        """What the measurement carries for the true output ``y`` and state ``x``: the
        measured position and the sensed state (empty when the sensor measures the output
        only; with noise or quantisation the position component ``x[0]`` is the measured
        one, the derivatives stay exact). An exact state sensor returns ``(y, x)`` as is.

        >>> Sensor("output", quantum=0.5).sample(0.3, (0.3, 1.0), 0.0)
        (0.5, ())
        >>> Sensor().sample(0.3, (0.3, 1.0), 0.7)
        (0.3, (0.3, 1.0))
        """
        if self.exact:
            return (y, ()) if self.measures == "output" else (y, x)
        ym = self.measure(y, z)
        return (ym, ()) if self.measures == "output" else (ym, (ym, *x[1:]))


def _check_periods(n_periods: int) -> None:
    if isinstance(n_periods, bool) or not isinstance(n_periods, int | np.integer):
        raise ValueError("n_periods: must be an integer")
    if n_periods < 0:
        raise ValueError("n_periods: must be non-negative")


def _stream(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(SENSOR_STREAM,)))


def sensor_noise(seed: int, n_periods: int) -> FloatArray:
    """Standard-normal draws ``z_k``, ``k = 0..n_periods-1``, for the sensor of a run.

    They come from child ``SENSOR_STREAM`` of ``SeedSequence(seed)``, independent of the
    network's children 0-2, so the same ``seed`` keeps its network realisation.

    >>> z = sensor_noise(7, 1000)
    >>> bool(abs(z.mean()) < 0.1 and abs(z.std() - 1) < 0.1)
    True
    """
    _check_periods(n_periods)
    return _stream(seed).standard_normal(n_periods)


def sensor_noise_batch(seeds: Sequence[int], n_periods: int) -> FloatArray:
    """:func:`sensor_noise` for many runs: row ``i`` equals ``sensor_noise(seeds[i], n_periods)``.

    >>> sensor_noise_batch([1, 2], 4).shape
    (2, 4)
    """
    _check_periods(n_periods)
    out = np.empty((len(seeds), n_periods))
    for i, seed in enumerate(seeds):
        out[i] = _stream(seed).standard_normal(n_periods)
    return out
