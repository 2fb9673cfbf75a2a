"""Wall time of ``dualrate reproduce`` (``make demo``'s job) against the bar of 30 s.

Runs ``dualrate reproduce --out DIR`` as a whole process ``--rounds`` times. With
``--against SRC`` (the ``src`` folder of another checkout, e.g. a ``git worktree`` of an older
commit) it alternates that code with this one, run by run, prints the ratio of the median
wall times, and checks that both wrote the same tables (every JSON file with the timing
fields left out): a speed-up must change no number.

This machine's speed changes by up to 2x within the hour, so the script also prints a probe
taken before each run: the CPU seconds of a fixed pure-Python loop. Read an absolute time
beside it, and compare code by the ratio of an alternated run.

    python benchmarks/reproduce_time.py [--rounds 1] [--against ../old/src]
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

BAR_S = 30.0
TIMING = ("timings_s",)
"""Fields that measure the run rather than describe its result."""


def probe() -> float:
    """CPU seconds of a fixed pure-Python loop: the machine's speed at this moment."""
    t0 = time.process_time()
    acc = 0.0
    for i in range(2_000_000):
        acc += i * 0.5
    return time.process_time() - t0


def _drop(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [_drop(v) for v in obj]
    return obj


def tables(out: Path) -> dict[str, Any]:
    """Every JSON file the run wrote, timing fields left out."""
    return {p.name: _drop(json.loads(p.read_text())) for p in sorted(out.glob("*.json"))}


def run(src: str | None, out: Path) -> float:
    """Wall seconds of one ``dualrate reproduce`` with ``src`` first on the path (None: this
    checkout's installed code)."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = src
    argv = [sys.executable, "-m", "dualrate.cli", "reproduce", "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=1, help="runs of each side (default 1)")
    ap.add_argument("--against", help="src folder of other code to alternate with")
    args = ap.parse_args()
    sides: list[tuple[str, str | None]] = [("this", None)]
    if args.against:
        sides = [("against", str(Path(args.against).resolve())), *sides]
    walls: dict[str, list[float]] = {name: [] for name, _ in sides}
    outputs: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="dualrate-reproduce-") as tmp:
        for r in range(1, args.rounds + 1):
            for name, src in sides:
                p = probe()
                out = Path(tmp) / f"{name}-{r}"
                wall = run(src, out)
                walls[name].append(wall)
                outputs.setdefault(name, tables(out))
                load = os.getloadavg()[0]
                print(f"round {r}: {name:8s} {wall:6.1f} s   (probe {p:.3f} s, load {load:.2f})")
    med = {name: statistics.median(v) for name, v in walls.items()}
    verdict = "met" if med["this"] < BAR_S else "missed"
    print(f"median wall, this code: {med['this']:.1f} s (bar {BAR_S:.0f} s: {verdict})")
    if "against" in med:
        same = outputs["against"] == outputs["this"]
        print(f"median wall, --against: {med['against']:.1f} s")
        print(f"ratio against / this: {med['against'] / med['this']:.2f}")
        print(f"tables identical (timing fields left out): {same}")
        if not same:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
