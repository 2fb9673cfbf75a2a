"""``dualrate montecarlo``: distributions of J1, J2, E and O over many network realisations.

Simulate many independent network realisations with the batch engine. Run i uses seed
SEED + i for its network and its sensor draws (what `dualrate simulate --seed SEED+i`
replays); each run also simulates nominal and DD-NP, so that E, O, J1 and J2 are defined.
Writes DIR/montecarlo.json with the 5/25/50/75/95 percentiles and the mean.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dualrate.commands import _options as opt
from dualrate.outputs import check_folder, write_json

if TYPE_CHECKING:  # the engine is imported by run(), so that --help stays fast
    from dualrate.scenarios import Scenario
    from dualrate.simulate.budget import FirstChunkEta


def register(sub: Any) -> None:
    p = opt.add_command(sub, __name__, __doc__, run)
    opt.add_scenario(p)
    opt.add_strategy(p)
    opt.add_runs(p, 1000)
    opt.add_duration(p)
    opt.add_seed(p, "first seed")
    opt.add_variant(p, mismatch=True)
    p.add_argument(
        "--chunk",
        type=int,
        default=2500,
        help="runs simulated together, one task of a worker (default 2500)",
    )
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run on Dask distributed: a scheduler address, or 'local' for a LocalCluster",
    )
    opt.add_out(p, "out/montecarlo")


_BAR = "{l_bar}{bar}| {n:.0f}/{total_fmt} runs [{elapsed}<{remaining}]"


def run(args: argparse.Namespace) -> int:
    from dualrate.parallel import default_workers, start_workers
    from dualrate.simulate.budget import check_memory

    opt.at_least(args, "runs")
    opt.at_least(args, "chunk")
    check_memory(args.runs, opt.strategies(args))  # before any allocation
    check_folder(args.out, "--out", ["montecarlo.json"])
    if args.workers is None:
        args.workers = default_workers()
    workers = opt.at_least(args, "workers")
    tasks = -(-args.runs // args.chunk)
    if args.dask is None and min(workers, tasks) > 1:
        # The workers import the engine while this process loads the scenario; this process
        # does not import the engine.
        start_workers(min(workers, tasks), preload=ENGINE_MODULES)
    from tqdm import tqdm

    from dualrate.scenarios import load_scenario
    from dualrate.simulate.montecarlo import timed_montecarlo

    sc = opt.variant(args, load_scenario(args.scenario))
    dur = opt.duration(args, sc)
    names = opt.strategies(args)
    seed = sc.seed if args.seed is None else args.seed
    watch = first_chunk_eta(sc, names, dur, args.runs, args.chunk, min(workers, tasks))
    with tqdm(total=args.runs, desc="montecarlo", unit="run", bar_format=_BAR, disable=None) as bar:
        stats, perf = timed_montecarlo(
            sc.system(),
            sc.network,
            names,
            runs=args.runs,
            duration=dur,
            seed=seed,
            chunk=args.chunk,
            progress=bar.update,
            workers=workers,
            dask=args.dask,
            watch=watch,
        )
        bar.n = args.runs  # the per-period shares are floats
        bar.refresh()
    out = Path(args.out)
    doc = dict(stats)
    doc["meta"] = {
        "scenario": sc.name,
        "duration": dur,
        "seed": seed,
        "strategies": [n for n in stats if n != "runs"],
        **perf,
    }
    write_json(out / "montecarlo.json", doc)
    print(format_stats(stats))
    print(
        f"{perf['basic_steps']:.3g} basic steps in {perf['wall_s']:.2f} s "
        f"({perf['basic_steps_per_s']:.3g} steps/s), peak RSS {perf['peak_rss_mb']:.0f} MB"
    )
    print(f"wrote {out}/montecarlo.json")
    return 0


ETA_FROM = 10_000
"""Runs from which the ETA is told, from the first chunk's first periods."""


ENGINE_MODULES = ("dualrate.simulate.montecarlo", "dualrate.simulate.batch.engine", "scipy.linalg")
"""What the fork server imports for workers that run the batch engine: the engine, numba's
kernel included, and scipy.linalg, for the plants' discretisations. Imported there, while
this process loads the scenario; a worker that imported them at its first task would spend
a second or more on it."""


def first_chunk_eta(
    sc: Scenario, names: list[str], duration: float, runs: int, chunk: int, workers: int
) -> FirstChunkEta | None:
    """With :data:`ETA_FROM` runs or more: the watcher that tells the memory the results take
    and the ETA (stderr), from the first chunk's first periods as it runs. It costs nothing;
    a probe beforehand cost a tenth of the runs' time."""
    from dualrate.simulate.budget import FirstChunkEta, result_bytes

    if runs < ETA_FROM:
        return None
    tm = sc.config.timing
    mb = result_bytes(runs, names) / 1e6
    text = f"dualrate montecarlo: {runs} runs, results about {mb:.3g} MB"
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    return FirstChunkEta(text, runs=runs, n_periods=n_periods, chunk=chunk, workers=workers)


def format_stats(stats: dict[str, Any]) -> str:
    """Median [p5, p95] of each index, one line per strategy."""
    from dualrate.simulate.montecarlo import METRICS

    lines = [f"{stats['runs']} runs; median [p5, p95]"]
    lines.append(f"{'strategy':<9}" + "".join(f"{m:>28}" for m in METRICS))
    for name, row in stats.items():
        if name == "runs":
            continue
        cells = []
        for m in METRICS:
            d = row[m]
            if d["p50"] is None:
                cells.append(f"{'-':>28}")
            else:
                cells.append(f"{d['p50']:>10.4g} [{d['p5']:.4g}, {d['p95']:.4g}]".rjust(28))
        lines.append(f"{name:<9}" + "".join(cells))
    return "\n".join(lines)
