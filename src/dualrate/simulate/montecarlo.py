"""Monte Carlo over network realisations with the batch engine: per-run indexes and statistics.

Run ``i`` sees the realisation ``network.realise(n_periods, seed + i, t)`` and, with a
noisy or quantised sensor, the draws ``sensor_noise(seed + i, n_periods)``: what
``dualrate simulate --seed <seed + i>`` replays, so any run can be looked at alone. Each
run simulates nominal and DD-NP besides the asked strategies, so that E, O (against
nominal) and J1, J2 (against DD-NP) are defined per run.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> sc = load_scenario("paper")
>>> res = simulate_runs(sc.system(), sc.network, ["di-p"], runs=4, duration=2.0, seed=1)
>>> out = summarise_runs(res, 4)
>>> sorted(out)
['dd-np', 'di-p', 'nominal', 'runs']
>>> sorted(out["di-p"])
['E', 'J1', 'J2', 'O']
"""

from __future__ import annotations

import math
import resource
import sys
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dualrate.network.model import NetworkModel
from dualrate.parallel import run_tasks, worker_cpu_s
from dualrate.simulate.batch.result import BatchResult
from dualrate.system import System

if TYPE_CHECKING:
    from dualrate.simulate.budget import FirstChunkEta

STATS = ("p5", "p25", "p50", "p75", "p95", "mean")
METRICS = ("J1", "J2", "E", "O")


def describe(values: np.ndarray) -> dict[str, float | None]:
    """Percentiles 5, 25, 50, 75, 95 and the mean, ignoring NaN (``None`` if all are NaN)."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return dict.fromkeys(STATS)
    q = np.percentile(v, [5, 25, 50, 75, 95])
    out: dict[str, float | None] = {s: float(x) for s, x in zip(STATS[:5], q, strict=True)}
    out["mean"] = float(v.mean())
    return out


def peak_rss_mb() -> float:
    """Peak resident memory of this process, MB."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024 * 1024) if sys.platform == "darwin" else rss / 1024


def simulate_runs(
    system: System,
    network: NetworkModel,
    strategies: Sequence[str],
    *,
    runs: int,
    duration: float,
    seed: int,
    chunk: int = 1000,
    progress: Callable[[float], None] | None = None,
    workers: int = 1,
    dask: str | None = None,
    watch: FirstChunkEta | None = None,
) -> BatchResult:
    """Per-run indexes of ``runs`` realisations, drawn and simulated ``chunk`` at a time.

    Run ``i`` uses seed ``seed + i`` for its network and its sensor's draws
    (:func:`~dualrate.simulate.batch.realise_batch` with ``system.sensor``).

    ``progress`` is called as the runs go with the share of runs finished (floats that add
    up to ``runs``). The chunks are the tasks of :func:`dualrate.parallel.run_tasks` on
    ``workers`` processes (or on Dask at ``dask``); the runs are cut into chunks the same
    way whatever ``workers``, so the result does not depend on it. ``watch`` is told of
    the first chunk's start and periods, in the process that runs it.
    """
    if runs < 1:
        raise ValueError("runs: must be positive")
    tm = system.config.timing
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    tasks = [
        (system, network, strategies, seed + lo, seed + min(runs, lo + chunk), n_periods, duration)
        for lo in range(0, runs, chunk)
    ]
    out = BatchResult()
    if (workers == 1 or len(tasks) == 1) and dask is None:
        for i, task in enumerate(tasks):  # in this process, with progress as each period ends
            out.extend(_simulate_chunk(*task, progress=progress, watch=None if i else watch))
        return out
    work: list[tuple[Any, ...]] = list(tasks)
    if watch is not None:  # to the worker of the first chunk
        work[0] = (*tasks[0], None, watch)

    def done(i: int) -> None:
        if progress is not None:
            progress(float(tasks[i][4] - tasks[i][3]))

    for res in run_tasks(_simulate_chunk, work, workers=workers, dask=dask, done=done):
        out.extend(res)
    return out


def _simulate_chunk(
    system: System,
    network: NetworkModel,
    strategies: Sequence[str],
    first: int,
    stop: int,
    n_periods: int,
    duration: float,
    progress: Callable[[float], None] | None = None,
    watch: FirstChunkEta | None = None,
) -> BatchResult:
    """Runs ``first .. stop - 1`` (their seeds) of :func:`simulate_runs`: one task."""
    if watch is not None:  # told of the start, then of each period as progress is
        watch.start()
        progress = _Both(progress, watch)
    # The engine (and numba, its compiler) is imported where a chunk runs: a parent that
    # hands every chunk to workers does not import it while they start.
    from dualrate.simulate.batch import realise_batch, simulate_batch

    seeds = list(range(first, stop))
    real = realise_batch(network, n_periods, seeds, system.config.timing.t, sensor=system.sensor)
    return simulate_batch(
        system, strategies, real, duration=duration, chunk=stop - first, progress=progress
    )


class _Both:
    """Two progress callbacks as one."""

    def __init__(self, *calls: Callable[[float], None] | None) -> None:
        self.calls = [c for c in calls if c is not None]

    def __call__(self, share: float) -> None:
        for c in self.calls:
            c(share)


def summarise_runs(res: BatchResult, runs: int) -> dict[str, Any]:
    """``{"runs": N, strategy: {J1|J2|E|O: {p5, p25, p50, p75, p95, mean}}}``."""
    out: dict[str, Any] = {"runs": runs}
    for name in res.E:
        out[name] = {m: describe(getattr(res, m)[name]) for m in METRICS}
    return out


def timed_montecarlo(
    system: System,
    network: NetworkModel,
    strategies: Sequence[str],
    **kwargs: Any,
) -> tuple[dict[str, Any], dict[str, float]]:
    """:func:`simulate_runs` summarised (:func:`summarise_runs`), and its performance: wall
    and CPU time, steps per second, peak RSS."""
    t0, c0, w0 = time.perf_counter(), time.process_time(), worker_cpu_s()
    res = simulate_runs(system, network, strategies, **kwargs)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0 + worker_cpu_s() - w0  # with the workers' tasks
    perf = {
        "wall_s": wall,
        "cpu_s": cpu,
        "basic_steps": float(res.steps),
        "basic_steps_per_s": res.steps / wall if wall > 0 else math.inf,
        "peak_rss_mb": peak_rss_mb(),
    }
    return summarise_runs(res, kwargs["runs"]), perf
