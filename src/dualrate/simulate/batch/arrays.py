"""Scalar laws applied to arrays of runs: the few the batch engine needs in array form.

Where a scalar law's arithmetic is elementwise (``PI.update``, ``PD.slot``, a
``GainSchedule``, ``Plant.actuate``), the engine calls it on arrays of shape ``(R,)``
instead of copying it; :func:`on_arrays` only retypes it. :func:`pd_action` is the one copy:
:class:`~dualrate.controllers.pd.PD` holds one pair of gains, validated as scalars, while a
delay-dependent actuator has a pair per run.

Examples
--------
>>> import numpy as np
>>> from dualrate.controllers.pi import PI
>>> update = on_arrays(PI(NT=0.2, Ti=3.5).update)
>>> update(np.zeros(2), np.zeros(2), 1.0, np.array([0.0, 0.5])).tolist()
[1.0, 0.5]
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np
import numpy.typing as npt

from dualrate.config import ControllerConfig
from dualrate.plant import FloatArray, Plant

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


def on_arrays(law: Callable[..., float]) -> Callable[..., FloatArray]:
    """``law``, a scalar method whose arithmetic is elementwise, typed for arrays of runs.

    Its hints say ``float``; its operations take numpy arrays as they are, so calling it on
    arrays gives, run by run, exactly what it gives on floats.
    """
    return cast(Callable[..., FloatArray], law)


def actuator_fn(plant: Plant) -> Callable[[FloatArray], FloatArray]:
    """Mirrors :meth:`dualrate.plant.Plant.actuate` on arrays (it takes them as they are);
    the identity for a linear actuator, which skips the copy ``Plant.actuate`` makes."""
    if plant.actuation.is_linear:
        return lambda u: u
    return plant.actuation.on_arrays()


def pd_gains(
    config: ControllerConfig, tau: float | FloatArray | None, shape: tuple[int, ...]
) -> tuple[FloatArray, FloatArray]:
    """Mirrors :meth:`dualrate.config.ControllerConfig.pd`: ``(Kp, Td / T)`` of
    ``config.pd(tau)`` as arrays of ``shape``, for a delay per run.

    The schedule is called on the array of delays; one that does not take arrays (a custom
    :class:`~dualrate.controllers.schedule.GainSchedule`) is called per run.
    """
    T = config.timing.T
    if tau is None:
        k: float | FloatArray = config.Kp
        td: float | FloatArray = config.Td
    else:
        try:
            k, td = config.schedule(tau, config.Kp, config.Td)  # type: ignore[arg-type]
            k, td = np.asarray(k, dtype=float), np.asarray(td, dtype=float)
        except (TypeError, ValueError):
            pairs = [config.schedule(float(v), config.Kp, config.Td) for v in np.ravel(tau)]
            k = np.array([p[0] for p in pairs]).reshape(np.shape(tau))
            td = np.array([p[1] for p in pairs]).reshape(np.shape(tau))
    kk = np.broadcast_to(np.asarray(k, dtype=float), shape).copy()
    dd = np.broadcast_to(np.asarray(td, dtype=float) / T, shape).copy()
    return kk, dd


def pd_action(
    K: FloatArray | float, d: FloatArray | float, ubar: FloatArray, ubar_prev: FloatArray
) -> FloatArray:
    """Mirrors :meth:`dualrate.controllers.pd.PD.action`, same operations, with gains per run
    (``K`` and ``d = Td / T``): a copy, since a ``PD`` holds one pair of scalar gains."""
    return K * (1.0 + d) * ubar - K * d * ubar_prev
