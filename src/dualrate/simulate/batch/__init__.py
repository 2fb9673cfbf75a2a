"""Batch engine: many independent runs at once, vectorised over runs, with the same semantics.

The engine reproduces :func:`dualrate.simulate.reference.simulate` (and so the nodes of
:mod:`dualrate.nodes` and the prediction stage of :mod:`dualrate.prediction`) for ``R``
runs at a time. Every per-run quantity of the remote controller and the actuator is an
array of shape ``(R,)``; each vectorised class or function names the scalar one it mirrors.

- :mod:`~dualrate.simulate.batch.realisation`: :class:`BatchRealisation`, the losses,
  delays and sensor draws of ``R`` runs, and :func:`realise_batch`, which draws them as
  :meth:`~dualrate.network.model.NetworkModel.realise` and
  :func:`~dualrate.sensing.sensor_noise` do, one seed per run.
- :mod:`~dualrate.simulate.batch.seeding`: the runs' seed sequences for all seeds at once
  (``SeedSequence(seed, spawn_key=(j,))``).
- :mod:`~dualrate.simulate.batch.predictor`: the prediction stage (``Predictor``).
- :mod:`~dualrate.simulate.batch.estimator`: the remote's state estimators for output
  sensing (``KalmanEstimator``, ``DifferenceEstimator``).
- :mod:`~dualrate.simulate.batch.remote` and :mod:`~dualrate.simulate.batch.actuator`: the
  two nodes (``RemoteController``, ``Actuator``).
- :mod:`~dualrate.simulate.batch.lanes`: one strategy's loop, which walks the actuator
  through :class:`~dualrate.nodes.PeriodSchedule` as the reference simulator does.
- :mod:`~dualrate.simulate.batch.engine`: :class:`BatchEngine`, the plant's outputs of a
  period as rows and columns of one product, the metrics reduced period by period, and
  :func:`simulate_batch`.
- :mod:`~dualrate.simulate.batch.kernel`: the compiled kernel that forms a period's outputs
  and folds them into the metrics (numba).
- :mod:`~dualrate.simulate.batch.arrays`: the scalar laws called on arrays.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> from dualrate.simulate.batch import realise_batch, simulate_batch
>>> sc = load_scenario("paper")
>>> real = realise_batch(sc.network, 10, seeds=[1, 2, 3], t=sc.config.timing.t)
>>> out = simulate_batch(sc.system(), ["di-p"], real, duration=2.0)
>>> out.E["nominal"].shape
(3,)
>>> bool((out.E["nominal"] == 0).all())
True
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dualrate.simulate.batch.engine import BatchEngine, simulate_batch
    from dualrate.simulate.batch.realisation import BatchRealisation, realise_batch
    from dualrate.simulate.batch.result import BatchResult

__all__ = ["BatchEngine", "BatchRealisation", "BatchResult", "realise_batch", "simulate_batch"]

_HOME = {
    "BatchEngine": "engine",
    "simulate_batch": "engine",
    "BatchRealisation": "realisation",
    "realise_batch": "realisation",
    "BatchResult": "result",
}


def __getattr__(name: str) -> Any:
    """The engine's names, imported when first asked for: the runtime's remote imports the
    predictor and the estimators of this package, and not the engine's compiled kernel
    (numba takes about half a second to import)."""
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)
