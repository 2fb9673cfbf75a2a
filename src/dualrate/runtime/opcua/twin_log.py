r"""The twin's log as the plant's record of a run (without importing asyncua).

Through the twin the plant is the twin: the output of a run is the twin's own trajectory,
rebuilt exactly from the writes it logged (as it applied them) by the same ZOH integration.
The grid is the basic period ``t`` of the local's scenario time: each write is placed at
``(wall - mono_start) / time_scale``, its instant on the host's monotonic clock against the
local's scenario time 0 (its stats' ``mono_start``). The twin's own ``t`` starts at its
first write instead, which reaches it a transit after the local's t = 0.

>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "twin.csv")
>>> _ = open(path, "w").write("t,u,y,wall\n0.0,0.5,0.0,100.0002\n0.2,0.25,0.01,100.1002\n")
>>> [(round(t, 6), u) for t, u in read_twin_log(path, mono_start=100.0, time_scale=0.5)]
[(0.0004, 0.5), (0.2004, 0.25)]
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dualrate.scenarios import Scenario


def read_twin_log(
    path: str | Path,
    *,
    mono_start: float | None = None,
    time_scale: float = 1.0,
    axis: str | None = None,
) -> list[tuple[float, float]]:
    """``(t, u)`` of the writes in a twin's log (of ``axis`` when it has several): the
    twin's ``t``, or with ``mono_start`` the scenario time of a clock that was 0 there."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if axis is None or r.get("axis", "") == axis]
    if mono_start is None:
        return [(float(r["t"]), float(r["u"])) for r in rows]
    return [((float(r["wall"]) - mono_start) / time_scale, float(r["u"])) for r in rows]


def fine_log_of_run(
    folder: Path,
    sc: Scenario,
    duration: float,
    *,
    twin: Path | None = None,
    axis: str | None = None,
) -> None:
    """``folder/fine.csv`` of an experiment's run through the twin: ``t,r,y,u`` at every
    basic period of the sensor periods the local logged (``log.csv``, within ``duration``),
    rebuilt exactly from the twin's writes (``twin``, default ``folder/twin.csv``; those of
    ``axis`` on a twin of several) on the local's scenario time (``local.json``): the local's
    ``--fine-log`` format, with the twin as the plant (``sc``: the axis's scenario)."""
    import numpy as np

    from dualrate.runtime.plant_io import write_trajectory_csv

    local = json.loads((folder / "local.json").read_text())
    with open(folder / "log.csv") as f:
        periods = sum(1 for _ in f) - 1
    events = read_twin_log(
        folder / "twin.csv" if twin is None else twin,
        mono_start=local["mono_start"],
        time_scale=local["time_scale"],
        axis=axis,
    )
    tm = sc.config.timing
    n = min(tm.steps(duration), periods * tm.steps_per_period)
    t = np.arange(n, dtype=np.float64) * tm.t
    write_trajectory_csv(folder / "fine.csv", sc.plant(), sc.reference, events, t)
