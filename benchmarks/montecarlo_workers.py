"""Whole-process throughput of ``dualrate montecarlo`` on one worker and on two.

Runs ``dualrate montecarlo --scenario paper --strategy di-p --runs 10000 --duration 40``
with ``--workers 1`` and ``--workers 2``, alternating, ``--rounds`` times each; checks that
every montecarlo.json is the same once the timing fields are left out; and prints the
ratio of the median wall times (one worker over two) against the bar 1.7. The machine's
load average is printed beside it: other processes on the machine lower the ratio.

Beside it, each round measures what the machine itself gives two processes: a fixed
CPU-bound task (a pure Python loop, :data:`CEILING_TASK`) run alone, then twice at once. Its
ratio (alone x 2 over the slower of the two) is the most two workers can give on this
machine at that time; a shared machine's cores do not always scale by 2.

Usage: ``python benchmarks/montecarlo_workers.py [--rounds N] [--runs R] [--duration S]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

BAR = 1.7
CEILING_TASK = "s = 0\nfor i in range(4_000_000):\n    s += i\n"
"""The ceiling's task: a second or so of one core, the interpreter's own work only."""
TIMING = ("wall_s", "cpu_s", "basic_steps_per_s", "peak_rss_mb")
"""Fields of ``meta`` that measure the run rather than describe its result."""


def dualrate_argv() -> list[str]:
    """The console script beside this interpreter, or the CLI run through ``-c``."""
    script = Path(sys.executable).with_name("dualrate")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from dualrate.cli import main; sys.exit(main())"]


def run(workers: int, args: argparse.Namespace, out: Path) -> tuple[float, dict[str, Any]]:
    """Wall time of one whole process, and its montecarlo.json without the timing fields."""
    argv = [
        *dualrate_argv(),
        "montecarlo",
        "--scenario",
        "paper",
        "--strategy",
        "di-p",
        "--runs",
        str(args.runs),
        "--duration",
        str(args.duration),
        "--workers",
        str(workers),
        "--out",
        str(out),
    ]
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    doc = json.loads((out / "montecarlo.json").read_text())
    for key in TIMING:
        doc["meta"].pop(key)
    return wall, doc


def _task_wall(procs: int) -> float:
    """Wall time of :data:`CEILING_TASK` run ``procs`` times at once: the slowest's."""
    t0 = time.perf_counter()
    ps = [subprocess.Popen([sys.executable, "-c", CEILING_TASK], stdout=subprocess.DEVNULL)
          for _ in range(procs)]  # fmt: skip
    for p in ps:
        p.wait()
    return time.perf_counter() - t0


def machine_scaling() -> float:
    """Two processes' throughput over one's, on :data:`CEILING_TASK` (2.0: perfect)."""
    return 2 * _task_wall(1) / _task_wall(2)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument("--runs", type=int, default=10000, help="realisations (default 10000)")
    parser.add_argument("--duration", type=float, default=40.0, help="s (default 40)")
    args = parser.parse_args()
    walls: dict[int, list[float]] = {1: [], 2: []}
    docs: list[dict[str, Any]] = []
    ceilings: list[float] = []
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for workers in (1, 2):
                wall, doc = run(workers, args, Path(tmp) / f"w{workers}-{r}")
                walls[workers].append(wall)
                docs.append(doc)
                loads.append(os.getloadavg()[0])
                print(f"round {r + 1}: --workers {workers}: {wall:.2f} s", flush=True)
            ceilings.append(machine_scaling())
            print(f"round {r + 1}: the machine's own two-process scaling: {ceilings[-1]:.2f}x")
    same = all(d == docs[0] for d in docs)
    one, two = statistics.median(walls[1]), statistics.median(walls[2])
    ratio = one / two
    print(f"montecarlo.json identical across all runs (timing fields left out): {same}")
    print(f"median wall: --workers 1 {one:.2f} s, --workers 2 {two:.2f} s")
    print(f"throughput ratio 2 workers / 1 worker: {ratio:.2f} (bar {BAR})")
    print(
        f"the machine's own two-process scaling, same rounds: median "
        f"{statistics.median(ceilings):.2f}x (from {min(ceilings):.2f} to {max(ceilings):.2f})"
    )
    print(
        f"1-min load average during the runs: {min(loads):.2f} to {max(loads):.2f} "
        f"on {os.cpu_count()} cores"
    )
    return 0 if same and ratio >= BAR else 1


if __name__ == "__main__":
    sys.exit(main())
