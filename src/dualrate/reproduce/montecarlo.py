"""Monte Carlo over network realisations, on a process pool.

One *job* is one seed: the scenario's network (or a variant's, from
:meth:`Scenario.variant <dualrate.scenarios.Scenario.variant>`) is realised with that seed
and every requested strategy runs on that same realisation. Its summary, the paper's
indexes of each strategy against nominal and DD-NP, is all that comes back to the parent
process, so jobs are cheap to ship.

The runner sits behind :func:`run_seeds` (one configuration) and :func:`run_jobs` (any
mix of configurations in one pool), so a faster engine can be swapped in later without
touching the tables.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> sc = load_scenario("paper")
>>> out = run_seeds(sc, [1], ("dd-np", "di-p"), duration=4.0, workers=1)
>>> sorted(out[0])
['dd-np', 'di-p', 'nominal']
>>> out[0]["dd-np"]["J1"]
0.0
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from dualrate.config import ControllerConfig
from dualrate.network.model import NetworkModel
from dualrate.parallel import run_tasks
from dualrate.plant import Plant
from dualrate.scenarios import Scenario
from dualrate.simulate import SimulationResult, simulate
from dualrate.summary import summarise
from dualrate.system import System

Summary = dict[str, dict[str, float | None]]
"""Per strategy: ``{E, O, J1, J2, IAE, overshoot_pct, settling_s}`` (see :func:`summarise`)."""

R = TypeVar("R")

PERCENTILES = (5, 25, 50, 75, 95)
"""Percentiles reported for a Monte Carlo band."""


@dataclass(frozen=True)
class Job:
    """One seed of one configuration.

    Attributes
    ----------
    seed : int
        Seed of the network realisation.
    strategies : tuple of str
        Networked strategies to run on it; nominal is always added (E and O need it).
    config : ControllerConfig or None
        Controller; ``None`` for the scenario's.
    network : NetworkModel or None
        Network; ``None`` for the scenario's.
    duration : float or None
        Seconds; ``None`` for the scenario's.
    """

    seed: int
    strategies: tuple[str, ...]
    config: ControllerConfig | None = None
    network: NetworkModel | None = None
    duration: float | None = None


def fast_system(
    sc: Scenario,
    *,
    config: ControllerConfig | None = None,
    q: float | None = None,
    r: float | None = None,
    reference: Callable[[float], float] | None = None,
) -> System:
    """``sc.system(...)`` with the plants kept for reuse (their discretisations are remembered)."""
    ref = reference if reference is not None else sc.reference
    return System(config or sc.config, _cached(sc, q, r), _cached(sc, 0.0, 0.0), ref)


_PLANTS: dict[tuple[int, float, float], tuple[Plant, Plant]] = {}


def _cached(sc: Scenario, q: float | None, r: float | None) -> Plant:
    """The scenario's plant for ``(q, r)`` (the model for ``(0, 0)``), kept for reuse."""
    qq = sc.mismatch[0] if q is None else q
    rr = sc.mismatch[1] if r is None else r
    key = (id(sc.model), qq, rr)
    hit = _PLANTS.get(key)
    if hit is None or hit[0] is not sc.model:
        plant = sc.model if (qq, rr) == (0.0, 0.0) else sc.model.with_mismatch(qq, rr)
        hit = _PLANTS[key] = (sc.model, plant)
    return hit[1]


_SCENARIO: Scenario | None = None
_REFERENCE: Callable[[float], float] | None = None
_NOMINAL: dict[tuple[ControllerConfig, float], SimulationResult] = {}


def _init(sc: Scenario) -> None:
    global _SCENARIO, _REFERENCE
    _SCENARIO = sc
    _REFERENCE = sc.reference
    _NOMINAL.clear()


def _run(job: Job) -> Summary:
    sc = _SCENARIO
    if sc is None:  # pragma: no cover - guarded by run_jobs
        raise RuntimeError("worker not initialised")
    cfg = job.config or sc.config
    duration = job.duration or sc.duration
    system = fast_system(sc, config=cfg, reference=_REFERENCE)
    key = (cfg, duration)
    if key not in _NOMINAL:
        _NOMINAL[key] = simulate(system, "nominal", duration=duration)
    net = job.network or sc.network
    tm = cfg.timing
    n_periods = -(-tm.steps(duration) // tm.steps_per_period)
    real = net.realise(n_periods, job.seed, tm.t)
    results = {"nominal": _NOMINAL[key]}
    for name in job.strategies:
        if name != "nominal":
            results[name] = simulate(system, name, real, duration=duration)
    return summarise(results, sc.reference)


def pool_map(
    sc: Scenario,
    fn: Callable[[Any], R],
    items: Sequence[Any],
    *,
    workers: int | None = None,
    progress: str | None = None,
    unit: str = "seed",
) -> list[R]:
    """``[fn(item) for item in items]`` on a process pool whose workers know ``sc``.

    ``fn`` must be a module-level function; inside it, :func:`worker_scenario` and
    :func:`worker_reference` give the scenario and its reference. ``workers`` as
    :func:`dualrate.parallel.run_tasks` has it (``None``: every core; 1 runs in this
    process); ``progress`` labels a tqdm bar on stderr (none when stderr is not a terminal),
    in ``unit`` (a task each).
    """
    bar = None
    if progress is not None:
        from tqdm import tqdm

        bar = tqdm(total=len(items), desc=progress, unit=unit, leave=False, disable=None)
    try:
        return run_tasks(
            fn,
            [(item,) for item in items],
            workers=workers,
            initializer=_init,
            initargs=(sc,),
            done=None if bar is None else lambda _: bar.update(),
        )
    finally:
        if bar is not None:
            bar.close()


def worker_scenario() -> Scenario:
    """The scenario of the current :func:`pool_map` worker."""
    if _SCENARIO is None:
        raise RuntimeError("not inside a pool_map worker")
    return _SCENARIO


def worker_reference() -> Callable[[float], float]:
    """The reference of the current :func:`pool_map` worker."""
    if _REFERENCE is None:
        raise RuntimeError("not inside a pool_map worker")
    return _REFERENCE


def run_jobs(
    sc: Scenario,
    jobs: Sequence[Job],
    *,
    workers: int | None = None,
    progress: str | None = None,
) -> list[Summary]:
    """Run ``jobs`` and return their summaries in the same order.

    Parameters
    ----------
    sc : Scenario
        Plant, model, reference and defaults.
    jobs : sequence of Job
    workers : int or None
        Processes; 1 runs in this process; ``None`` for every core.
    progress : str or None
        Label of a tqdm progress bar on stderr; ``None`` for no bar.
    """
    return pool_map(sc, _run, jobs, workers=workers, progress=progress)


def run_seeds(
    sc: Scenario,
    seeds: Iterable[int],
    strategies: Sequence[str] = ("dd-np", "dd-p", "di-p"),
    *,
    config: ControllerConfig | None = None,
    network: NetworkModel | None = None,
    duration: float | None = None,
    workers: int | None = None,
    progress: str | None = None,
) -> list[Summary]:
    """Per-seed summaries of ``strategies`` (plus nominal), each seed one realisation
    shared by all of them."""
    jobs = [Job(int(s), tuple(strategies), config, network, duration) for s in seeds]
    return run_jobs(sc, jobs, workers=workers, progress=progress)


def band(values: Sequence[float]) -> dict[str, float]:
    """``{"p5", "p25", "p50", "p75", "p95"}`` of ``values``.

    >>> band([0.0, 1.0, 2.0, 3.0, 4.0])["p50"]
    2.0
    """
    arr = np.asarray(values, dtype=float)
    return {f"p{q}": float(np.percentile(arr, q)) for q in PERCENTILES}
