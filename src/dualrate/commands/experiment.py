"""``dualrate experiment``: the paper's section 5 experiment (Table 4) as processes over UDP."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_folder, write_json
from dualrate.runtime.dashboard.options import add_dashboard_arguments, experiment_dashboard
from dualrate.strategies import STRATEGIES

R = TypeVar("R")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "experiment",
        help="run remote, relay and local on loopback for nominal and each strategy (Table 4)",
        description="Start remote, impairment relay and local as child processes for the "
        "nominal run (no impairment) and each strategy; compute J1, J2 against the nominal "
        "run, draw Figure 10/11-style plots, write DIR/summary.json (on SIGINT/SIGTERM: of the "
        'runs that finished, with "complete": false). A scenario with [reference_y] '
        "(lissajous) runs both axes: one remote, a relay and a local per axis on one clock; "
        "Figure 12 and DIR/report.md.",
    )
    # The networked strategies, as runtime.experiment.NETWORKED, without importing the runtime.
    networked = [s.name for s in STRATEGIES.values() if s.networked]
    p.add_argument("--strategy", default="all", choices=[*networked, "all"], help="default all")
    p.add_argument("--scenario", default="experiment", help="built-in name or TOML file")
    p.add_argument(
        "--duration", type=opt.finite, default=20.0, help="scenario seconds (default 20)"
    )
    p.add_argument("--time-scale", type=opt.finite, default=0.5, help="wall s per scenario s")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the relay's impairment and of the sensor's noise (default: the scenario's)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="SCHED_FIFO priority of remote and local (default: 10 if allowed, else 0)",
    )
    p.add_argument("--out", default="out/experiment", help="output folder")
    p.add_argument(
        "--plant-io",
        default="sim",
        choices=["sim", "opcua"],
        help="sim: the plant inside the local; opcua: a digital twin (dualrate twin) per run",
    )
    add_dashboard_arguments(p, local=False)
    p.set_defaults(func=run)


def format_table(summary: dict[str, Any]) -> str:
    """Table 4 analogue beside the paper's values, then the timing figures."""
    from dualrate.paper_values import TABLE4

    lines = [
        f"{'output':<8}{'E':>10}{'J1 %':>9}{'O':>10}{'J2 %':>9}   |"
        f"{'paper E':>9}{'J1 %':>8}{'O':>8}{'J2 %':>8}"
    ]

    def f(v: Any, w: int, p: int) -> str:
        return (
            f"{'-':>{w}}"
            if v is None or (isinstance(v, float) and math.isnan(v))
            else f"{v:>{w}.{p}f}"
        )

    for name, row in summary["strategies"].items():
        pp = TABLE4.get(name, {})
        lines.append(
            f"{name:<8}{f(row['E'], 10, 2)}{f(row['J1'], 9, 2)}{f(row['O'], 10, 4)}"
            f"{f(row['J2'], 9, 2)}   |{f(pp.get('E'), 9, 2)}{f(pp.get('J1'), 8, 2)}"
            f"{f(pp.get('O'), 8, 3)}{f(pp.get('J2'), 8, 2)}"
        )
    lines.append("")
    lines.append(
        f"{'run':<8}{'lateness p50':>13}{'p99':>8}{'max ms':>8}{'compute p50':>13}{'p99 ms':>8}"
        f"   packets lr sent/recv, rl sent/recv"
    )
    rows = dict(summary["strategies"])
    if "nominal" in summary:
        rows = {"nominal": summary["nominal"], **rows}
    for name, row in rows.items():
        la, rc, pk = row["lateness_ms"], row["remote_compute_ms"], row["packets"]
        lines.append(
            f"{name:<8}{f(la['p50'], 13, 3)}{f(la['p99'], 8, 3)}{f(la['max'], 8, 3)}"
            f"{f(rc['p50'], 13, 3)}{f(rc['p99'], 8, 3)}   "
            f"{pk['sent_lr']}/{pk['recv_lr']}, {pk['sent_rl']}/{pk['recv_rl']}"
        )
    return "\n".join(lines)


def run_options(args: argparse.Namespace, out: Path, prio: int) -> dict[str, Any]:
    """The options of the command that both experiments' runs take."""
    return dict(
        scenario=args.scenario,
        duration=args.duration,
        time_scale=args.time_scale,
        out=out,
        seed=args.seed,
        rt_priority=prio,
        plant_io=args.plant_io,
    )


def run_facts(
    args: argparse.Namespace, sc: Any, prio: int, actuations: str, **more: Any
) -> dict[str, Any]:
    """What both experiments' ``summary.json`` says of the run (``more`` among them), and
    where the metrics come from: the twin's log, or ``actuations``."""
    source = "twin's log of its writes" if args.plant_io == "opcua" else actuations
    return dict(
        scenario=sc.name,
        duration=args.duration,
        time_scale=args.time_scale,
        rt_priority=prio,
        **more,
        metrics_grid=f"basic period t = {sc.config.timing.t:g} s, from the {source}",
    )


def run_summarised(
    run: Callable[[Any], tuple[dict[str, Any], R]],
    partial: Callable[[dict[str, Any]], dict[str, Any]],
    facts: dict[str, Any],
    out: Path,
    total: int,
    table: Callable[[dict[str, Any]], str],
) -> tuple[dict[str, Any], R] | int:
    """``run(bar)``'s summary and results, the summary (with ``facts``, ``"complete": true``)
    written to ``out/summary.json``; or the exit code: 1 when a child failed, 130 when a
    signal stopped the runs, after writing the summary of those that finished (``partial``
    of them) with ``"complete": false`` and printing its ``table``. ``total``: the runs, for
    the progress bar. The one-axis and the two-axis experiments both end this way."""
    from tqdm import tqdm

    from dualrate.runtime.experiment import ChildError, Interrupted

    with tqdm(total=total, desc="experiment runs", file=sys.stderr) as bar:
        try:
            summary, results = run(bar)
        except ChildError as exc:
            print(f"dualrate experiment: error: {exc}", file=sys.stderr)
            return 1
        except Interrupted as exc:
            # The runs that finished, marked incomplete; the one going on is left out.
            part: dict[str, Any] = {"transport": "udp", "strategies": {}}
            if exc.runs:
                part = partial(exc.runs)
            part.update(facts, complete=False, reason=f"interrupted ({exc.signal})")
            write_json(out / "summary.json", part)
            print(table(part))
            print(
                f"dualrate experiment: interrupted ({exc.signal}); wrote {out}/summary.json "
                f"of the {len(exc.runs)} runs that finished",
                file=sys.stderr,
            )
            return 130
    summary.update(facts, complete=True, reason="finished")
    write_json(out / "summary.json", summary)
    return summary, results


def run(args: argparse.Namespace) -> int:
    from dualrate.paper_values import TABLE4
    from dualrate.runtime.experiment import NETWORKED, run_experiment, summarise_runs
    from dualrate.runtime.realtime import rt_priority_available
    from dualrate.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    if not args.duration > 0:
        raise InputError("--duration", "duration", "must be positive")
    if not args.time_scale > 0:
        raise InputError("--time-scale", "time_scale", "must be positive")
    out = Path(args.out)
    check_folder(out, "--out")
    strategies = list(NETWORKED) if args.strategy == "all" else ["dd-np", args.strategy]
    strategies = list(dict.fromkeys(strategies))
    prio = rt_priority_available() if args.rt_priority is None else args.rt_priority
    if sc.reference_y is not None:  # two axes (Figure 12): commands/_experiment_axes.py
        from dualrate.commands._experiment_axes import run_axes

        return run_axes(args, sc, strategies, prio)
    dashboard = experiment_dashboard(args.dashboard)
    facts = run_facts(args, sc, prio, "local's actuations", paper_table4=TABLE4)
    got = run_summarised(
        lambda bar: run_experiment(
            strategies, progress=bar, dashboard=dashboard, **run_options(args, out, prio)
        ),
        lambda runs: summarise_runs(runs, sc.reference, sc.config.timing.NT)[0],
        facts,
        out,
        1 + len(strategies),
        format_table,
    )
    if isinstance(got, int):
        return got
    summary, results = got
    from dualrate.plotting import close, plot_responses

    nom = {"nominal": results["nominal"]}
    dd: dict[str, Any] = {k: results[k] for k in ("dd-np", "dd-p") if k in results}
    if dd:
        last = results[list(dd)[-1]]
        fig = plot_responses(
            {**nom, **dd},
            last.realisation,
            title=f"{sc.name} over UDP: nominal vs DD-NP vs DD-P (Figure 10 style)",
            path=out / "figure10.png",
        )
        close(fig)
    if "di-p" in results:
        fig = plot_responses(
            {**nom, "di-p": results["di-p"]},
            results["di-p"].realisation,
            title=f"{sc.name} over UDP: nominal vs DI-P (Figure 11 style)",
            path=out / "figure11.png",
        )
        close(fig)
    print(format_table(summary))
    print(f"wrote {out}/")
    return 0
