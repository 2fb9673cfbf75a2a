"""The twin's ``t,u,y`` log as the plant's record of a run (without importing asyncua).

Through the twin the plant is the twin: the output of a run is the twin's own trajectory,
rebuilt exactly from the writes it logged (time and value, as it applied them) by the
same ZOH integration, on the grid of the basic period ``t`` of the twin's scenario time,
whose 0 is the first write, which the local makes at its scenario time 0.

>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "twin.csv")
>>> _ = open(path, "w").write("t,u,y\\n0.000012,0.5,0.0\\n0.1,0.25,0.01\\n")
>>> read_twin_log(path)
[(1.2e-05, 0.5), (0.1, 0.25)]
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dualrate.scenarios import Scenario


def read_twin_log(path: str | Path, axis: str | None = None) -> list[tuple[float, float]]:
    """``(t, u)`` of the writes in a twin's log (of ``axis`` when it has several)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [
        (float(r["t"]), float(r["u"])) for r in rows if axis is None or r.get("axis", "") == axis
    ]


def fine_log_of_run(folder: Path, sc: Scenario, duration: float) -> None:
    """``folder/fine.csv`` of an experiment's run through the twin: ``t,r,y,u`` at every
    basic period of the sensor periods the local logged (``log.csv``, within ``duration``),
    rebuilt exactly from the twin's writes (``twin.csv``): the local's ``--fine-log``
    format, with the twin as the plant."""
    import numpy as np

    from dualrate.runtime.plant_io import write_trajectory_csv

    with open(folder / "log.csv") as f:
        periods = sum(1 for _ in f) - 1
    tm = sc.config.timing
    n = min(tm.steps(duration), periods * tm.steps_per_period)
    t = np.arange(n, dtype=np.float64) * tm.t
    write_trajectory_csv(
        folder / "fine.csv", sc.plant(), sc.reference, read_twin_log(folder / "twin.csv"), t
    )
