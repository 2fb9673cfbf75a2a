"""Parameter sweeps: a grid over scenario parameters, a Monte Carlo per grid point.

A grid is written ``"p=0.1:0.5:5,M=1..5"``: ``a:b:n`` is ``n`` evenly spaced values from
``a`` to ``b``, ``a..b`` the integers from ``a`` to ``b``, ``a;b;c`` a list, and a single
number one value. The parameters (:data:`PARAMETERS`) change one scenario at a time
(:meth:`Scenario.variant <dualrate.scenarios.Scenario.variant>`); each grid point is one
task, so that the points can run on local processes or on Dask workers.

Examples
--------
>>> parse_grid("p=0.1:0.3:3,M=1..2")
{'p': [0.1, 0.2, 0.3], 'M': [1, 2]}
>>> [sorted(pt.items()) for pt in grid_points({'p': [0.1], 'M': [1, 2]})]
[[('M', 1), ('p', 0.1)], [('M', 2), ('p', 0.1)]]
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from dualrate.errors import InputError
from dualrate.scenarios.keys import VARIANT_KEYS

if TYPE_CHECKING:  # the engine is imported where it runs, so that --help stays fast
    from dualrate.scenarios import Scenario

_NUMERIC = (
    "p",
    "p_lr",
    "p_rl",
    "M",
    "H",
    "N",
    "q",
    "r",
    "eta",
    "phi",
    "tau_max",
    "quantum",
    "noise_std",
    "process_noise",
)
PARAMETERS: dict[str, str] = {k: VARIANT_KEYS[k] for k in _NUMERIC}
"""The numeric variant keys (:data:`dualrate.scenarios.VARIANT_KEYS`) a grid may sweep."""
INTEGER = ("M", "H", "N")


def _number(text: str, name: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError("--grid", name, f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError("--grid", name, "must be finite")
    return v


def parse_grid(text: str) -> dict[str, list[float | int]]:
    """``"p=0.1:0.5:5,M=1..5"`` -> ``{"p": [...], "M": [1, ..., 5]}`` (InputError if bad)."""

    grid: dict[str, list[float | int]] = {}
    if not text.strip():
        raise InputError("--grid", "grid", "is empty")
    for part in text.split(","):
        name, eq, spec = part.partition("=")
        name, spec = name.strip(), spec.strip()
        if not eq or not spec:
            raise InputError("--grid", name or part, "expected NAME=VALUES")
        if name not in PARAMETERS:
            raise InputError(
                "--grid", name, f"unknown parameter; choose from {', '.join(PARAMETERS)}"
            )
        if name in grid:
            raise InputError("--grid", name, "given twice")
        values: list[float | int]
        if ".." in spec:
            a, _, b = spec.partition("..")
            lo, hi = _number(a, name), _number(b, name)
            if lo != int(lo) or hi != int(hi) or hi < lo:
                raise InputError("--grid", name, f"{spec!r}: a..b needs integers a <= b")
            values = list(range(int(lo), int(hi) + 1))
        elif ":" in spec:
            bits = spec.split(":")
            if len(bits) != 3:
                raise InputError("--grid", name, f"{spec!r}: expected start:stop:count")
            start, stop, count = (_number(x, name) for x in bits)
            if count != int(count) or count < 1:
                raise InputError("--grid", name, f"{spec!r}: count must be a positive integer")
            import numpy as np

            values = [round(float(v), 12) for v in np.linspace(start, stop, int(count))]
        else:
            values = [_number(x, name) for x in spec.split(";")]
        if name in INTEGER:
            if any(v != int(v) for v in values):
                raise InputError("--grid", name, "must be integers")
            values = [int(v) for v in values]
        grid[name] = values
    return grid


def grid_points(grid: dict[str, list[float | int]]) -> list[dict[str, float | int]]:
    """Every combination of the grid, the last parameter varying fastest."""
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def apply_point(sc: Scenario, point: dict[str, float | int]) -> Scenario:
    """The scenario's variant at the grid point (:meth:`Scenario.variant`); InputError names a
    bad value."""
    try:
        return sc.variant(**point)
    except ValueError as exc:
        key, _, reason = str(exc).partition(": ")
        raise InputError("--grid", key, reason) from None


POINT_CHUNK = 1000
"""Runs of a point simulated together."""


def run_point(
    scenario: str,
    point: dict[str, float | int],
    strategies: Sequence[str],
    runs: int,
    duration: float | None,
    seed: int | None,
    chunk: int = POINT_CHUNK,
) -> dict[str, Any]:
    """One row of the sweep: the point's parameters and the statistics of every index.

    A self-contained task (it loads the scenario itself), so that it can run in another
    process or on a Dask worker.
    """
    from dualrate.scenarios import load_scenario
    from dualrate.simulate.montecarlo import METRICS, STATS, simulate_runs, summarise_runs

    v = apply_point(load_scenario(scenario), point)
    res = simulate_runs(
        v.system(),
        v.network,
        strategies,
        runs=runs,
        duration=v.duration if duration is None else duration,
        seed=v.seed if seed is None else seed,
        chunk=chunk,
    )
    stats = summarise_runs(res, runs)
    row: dict[str, Any] = dict(point)
    row["runs"] = runs
    for name, per in stats.items():
        if name == "runs":
            continue
        for m in METRICS:
            for s in STATS:
                row[f"{name}.{m}.{s}"] = per[m][s]
    return row
