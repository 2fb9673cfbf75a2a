"""``dualrate sweep``: Monte Carlo over a parameter grid (local processes or Dask); CSV + heat map.

Run `montecarlo` at every point of a grid and write DIR/sweep.csv (one row per grid point,
columns <param>..., runs, <strategy>.<index>.<stat>) and DIR/sweep.png (heat map over the
first two parameters). Grid: NAME=a:b:n (n values from a to b), NAME=a..b (integers),
NAME=a;b;c (a list).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path
from typing import Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_folder
from dualrate.simulate.sweep import PARAMETERS

Row = dict[str, Any]


def register(sub: Any) -> None:
    p = opt.add_command(sub, __name__, __doc__, run)
    p.description = f"{p.description} Parameters: " + ", ".join(
        f"{k} ({v})" for k, v in PARAMETERS.items()
    )
    opt.add_scenario(p)
    p.add_argument("--grid", required=True, help='e.g. "p=0.1:0.5:5,M=1..5"')
    opt.add_strategy(p)
    opt.add_runs(p, 200, "realisations per point")
    opt.add_duration(p)
    opt.add_seed(p, "first seed")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: cores)")
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run on Dask distributed: a scheduler address, or 'local' for a LocalCluster",
    )
    p.add_argument("--metric", default="J1.p50", help="figure: <index>.<stat> (default: J1.p50)")
    p.add_argument(
        "--format", default="csv", choices=["csv", "parquet"], help="table format (default csv)"
    )
    opt.add_out(p, "out/sweep")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from dualrate.commands.montecarlo import ETA_FROM
    from dualrate.parallel import default_workers, run_tasks
    from dualrate.scenarios import load_scenario
    from dualrate.simulate.budget import check_memory, format_duration, probe
    from dualrate.simulate.montecarlo import METRICS, STATS
    from dualrate.simulate.sweep import (
        POINT_CHUNK,
        apply_point,
        grid_points,
        parse_grid,
        run_point,
    )

    sc = load_scenario(args.scenario)
    grid = parse_grid(args.grid)
    points = grid_points(grid)
    opt.at_least(args, "runs")
    opt.duration(args, sc)
    index, _, stat = args.metric.partition(".")
    if index not in METRICS or stat not in STATS:
        raise InputError(
            "--metric", "metric", f"expected <{'|'.join(METRICS)}>.<{'|'.join(STATS)}>"
        )
    for pt in points:  # fail fast on a bad value, before any worker starts
        apply_point(sc, pt)
    names = opt.strategies(args)
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise InputError("--workers", "workers", "must be an integer >= 1")
    # Every worker keeps the results of its point's runs until their statistics are taken.
    check_memory(args.runs, names, concurrent=min(workers, len(points)))
    check_folder(args.out, "--out", [f"sweep.{args.format}", "sweep.png"])
    tasks = [(args.scenario, pt, names, args.runs, args.duration, args.seed) for pt in points]
    if len(points) * args.runs >= ETA_FROM:
        v = apply_point(sc, points[0])
        dur = v.duration if args.duration is None else args.duration
        seed = v.seed if args.seed is None else args.seed
        cost = probe(v.system(), v.network, names, duration=dur, seed=seed)
        rounds = -(-len(points) // min(workers, len(points)))
        eta = rounds * cost.eta(args.runs, POINT_CHUNK, 1)
        print(
            f"dualrate sweep: {len(points)} points x {args.runs} runs; ETA about "
            f"{format_duration(eta)} on {min(workers, len(points))} process(es) (a probe of "
            f"the first point: {cost.per_run * 1e3:.3g} ms a run)",
            file=sys.stderr,
            flush=True,
        )
    t0 = time.perf_counter()
    with tqdm(total=len(points), desc="sweep", unit="point", disable=None) as bar:
        table: list[Row] = run_tasks(
            run_point, tasks, workers=workers, dask=args.dask, done=lambda _: bar.update(1)
        )
    wall = time.perf_counter() - t0
    workers = min(workers, len(tasks))
    out = Path(args.out)
    path = write_table(table, out, args.format)
    plot_sweep(table, list(grid), names, args.metric, out / "sweep.png", title=sc.name)
    backend = f"dask {args.dask}" if args.dask else f"{workers} local process(es)"
    print(f"{len(table)} points x {args.runs} runs in {wall:.1f} s on {backend}")
    print(f"wrote {path} and {out}/sweep.png")
    return 0


def write_table(rows: list[Row], out: Path, fmt: str) -> Path:
    """Write the rows as ``sweep.csv`` (or ``sweep.parquet``, which needs pandas + pyarrow)."""
    cols = list(rows[0]) if rows else []
    if fmt == "parquet":
        try:
            import pandas as pd

            path = out / "sweep.parquet"
            pd.DataFrame(rows, columns=cols).to_parquet(path)
            return path
        except ImportError:
            raise InputError("--format", "format", "parquet needs pandas and pyarrow") from None
    path = out / "sweep.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r[c] is None else r[c] for c in cols])
    return path


def plot_sweep(
    rows: list[Row], params: list[str], strategies: list[str], metric: str, path: Path, title: str
) -> Any:
    """Heat map of ``metric`` over the first two parameters, one panel per strategy.

    With one parameter the panels are curves; further parameters are averaged over.
    Returns the figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    shown = [s for s in strategies if s != "nominal"]
    if metric.startswith("J") and len(shown) > 1:
        shown = [s for s in shown if s != "dd-np"]  # J of DD-NP is 0 by definition
    fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.6), squeeze=False)
    px = params[0]
    xs = sorted({r[px] for r in rows})
    py = params[1] if len(params) > 1 else None
    ys = sorted({r[py] for r in rows}) if py else []
    for ax, s in zip(axes[0], shown, strict=True):
        col = f"{s}.{metric}"

        def value(sel: list[Row], col: str = col) -> float:
            v = [float(r[col]) for r in sel if r.get(col) is not None]
            return float(np.mean(v)) if v else math.nan

        if py is None:
            ax.plot(xs, [value([r for r in rows if r[px] == x]) for x in xs], marker="o")
            ax.set_xlabel(px)
            ax.set_ylabel(metric)
        else:
            Z = np.array(
                [[value([r for r in rows if r[px] == x and r[py] == y]) for x in xs] for y in ys]
            )
            im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
            ax.set_xlabel(px)
            ax.set_ylabel(py)
            for iy in range(len(ys)):
                for ix in range(len(xs)):
                    if not math.isnan(Z[iy, ix]):
                        ax.text(
                            ix,
                            iy,
                            f"{Z[iy, ix]:.3g}",
                            ha="center",
                            va="center",
                            fontsize=7,
                            color="w",
                        )
            fig.colorbar(im, ax=ax, label=metric)
        ax.set_title(s)
    fig.suptitle(f"{title}: {metric}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig
