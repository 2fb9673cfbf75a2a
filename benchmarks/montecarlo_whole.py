"""The whole ``dualrate montecarlo`` process against ``forced_response``, on one worker and two.

In one run of this script:

1. ``control.forced_response`` on the bare 40,000-step LTI loop of
   ``benchmarks/batch_engine.py``: its steps per second, the ratio's baseline.
2. ``dualrate montecarlo --scenario paper --strategy di-p --runs 10000 --duration 40
   --workers 1`` as a subprocess, ``--rounds`` times, whole process included (interpreter
   start, imports, realisations, JSON): the first run (cold: the first after whatever ran
   before) and the median of the others (warm), as DI-P basic steps per second and as the
   ratio to 1 (bars: 1e8 steps/s and 400x).
3. The same with ``--workers 2``, alternating with 2: the ratio of the median wall times
   (bar 1.7x), and whether every montecarlo.json is the same once the timing fields are
   left out.

The 1-minute load average is printed beside the figures: other processes on the machine
lower them. Usage: ``python benchmarks/montecarlo_whole.py [--rounds N] [--runs R]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from batch_engine import forced_response_rate
from montecarlo_workers import run

RATIO_BAR = 400.0
STEPS_BAR = 1e8
WORKERS_BAR = 1.7


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument("--runs", type=int, default=10000, help="realisations (default 10000)")
    parser.add_argument("--duration", type=float, default=40.0, help="s (default 40)")
    args = parser.parse_args()
    from dualrate.scenarios import load_scenario

    steps = args.runs * load_scenario("paper").config.timing.steps(args.duration)
    loads = [os.getloadavg()[0]]
    fr, _ = forced_response_rate()
    print(f"forced_response, 40,000-step LTI loop: {fr:.3g} steps/s (the ratios' baseline)")
    walls: dict[int, list[float]] = {1: [], 2: []}
    docs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for workers in (1, 2):
                wall, doc = run(workers, args, Path(tmp) / f"w{workers}-{r}")
                walls[workers].append(wall)
                docs.append(doc)
                loads.append(os.getloadavg()[0])
                rate = steps / wall
                print(
                    f"round {r + 1}, --workers {workers}: {wall:.2f} s, "
                    f"{rate:.3g} DI-P steps/s, {rate / fr:.0f}x",
                    flush=True,
                )
    cold = walls[1][0]
    warm = statistics.median(walls[1][1:] or walls[1])
    print(f"whole process, one worker ({steps:.3g} DI-P basic steps):")
    for label, wall in (("cold (first run)", cold), ("warm (median of the rest)", warm)):
        rate = steps / wall
        print(
            f"  {label:26} {wall:6.2f} s  {rate:.3g} DI-P steps/s (bar {STEPS_BAR:.0e})  "
            f"{rate / fr:.0f}x forced_response (bar {RATIO_BAR:.0f}x)"
        )
    ratio = statistics.median(walls[1]) / statistics.median(walls[2])
    same = all(d == docs[0] for d in docs)
    print(f"two workers / one worker: {ratio:.2f}x (bar {WORKERS_BAR}), same JSON: {same}")
    print(f"1-min load average: {min(loads):.2f} to {max(loads):.2f} on {os.cpu_count()} cores")
    ok = same and steps / warm >= STEPS_BAR and steps / warm / fr >= RATIO_BAR
    return 0 if ok and ratio >= WORKERS_BAR else 1


if __name__ == "__main__":
    sys.exit(main())
