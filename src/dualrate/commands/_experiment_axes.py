"""``dualrate experiment`` on a two-axis scenario (``--scenario lissajous``): Figure 12 over UDP.

The runs are :func:`dualrate.runtime.experiment_axes.run_axes_experiment`'s; this module writes
``DIR/summary.json``, ``DIR/figure12.png`` (the run's four paths in the plane and both axes over
time with their losses), ``DIR/figure12-simulated.png`` (the simulator's Figure 12 on the same
scenario, duration and seed, as ``reproduce`` draws it) and ``DIR/report.md`` with the two
figures side by side and the per-axis table.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from dualrate.outputs import write_atomic


def _f(v: Any, w: int, p: int) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return f"{'-':>{w}}"
    return f"{v:>{w}.{p}f}"


def format_axes_table(summary: dict[str, Any]) -> str:
    """Per axis and strategy E, J1, O, J2 and the actuation lateness; the path error."""
    axes = summary["axes"]
    lines = [
        f"{'output':<8}{'axis':>5}{'E':>10}{'J1 %':>9}{'O':>10}{'J2 %':>9}"
        f"{'lateness p50':>14}{'p99':>8}{'max ms':>8}   packets lr sent/recv, rl sent/recv"
    ]
    rows = {"nominal": summary["nominal"], **summary["strategies"]}
    for name, entry in rows.items():
        for a in axes:
            row = entry[a]
            la, pk = row["lateness_ms"], row["packets"]
            lines.append(
                f"{name:<8}{a:>5}{_f(row['E'], 10, 2)}{_f(row['J1'], 9, 2)}"
                f"{_f(row['O'], 10, 4)}{_f(row['J2'], 9, 2)}{_f(la['p50'], 14, 3)}"
                f"{_f(la['p99'], 8, 3)}{_f(la['max'], 8, 3)}   "
                f"{pk['sent_lr']}/{pk['recv_lr']}, {pk['sent_rl']}/{pk['recv_rl']}"
            )
    if all("path" in e for e in rows.values()):
        lines.append("")
        lines.append(f"{'output':<8}{'path E (m)':>12}{'path J1 %':>11}")
        for name, entry in rows.items():
            lines.append(
                f"{name:<8}{_f(entry['path']['E'], 12, 3)}{_f(entry['path']['J1'], 11, 2)}"
            )
    return "\n".join(lines)


def write_report(path: Path, summary: dict[str, Any], table: str) -> None:
    """``report.md``: the run's Figure 12 beside the simulated one, and the table."""
    net = summary["axes_network"]
    seeds = ", ".join(f"{a}: relay {s['relay']}, sensor {s['sensor']}"
                      for a, s in summary["seeds"].items())  # fmt: skip
    text = "\n".join(
        [
            f"# Figure 12 over UDP: scenario {summary['scenario']}",
            "",
            f"{summary['duration']:g} s of scenario time at time scale "
            f"{summary['time_scale']:g}, SCHED_FIFO priority {summary['rt_priority']} (remote) "
            f"and {summary['rt_priority_local']} (locals); one remote serving both axes, one "
            f"relay and one local per axis on one clock"
            + (
                "; the plant: one OPC UA twin serving both axes"
                if summary.get("plant_io") == "opcua"
                else ""
            )
            + "; "
            f"network of the axes: {net} (seeds {seeds}).",
            "",
            "| over UDP (this run) | simulated (the same scenario, duration and seed) |",
            "| --- | --- |",
            "| ![Figure 12 over UDP](figure12.png) | "
            "![Figure 12 simulated](figure12-simulated.png) |",
            "",
            "E and O against the nominal run, J1 and J2 against DD-NP, per axis; the path "
            "error sums the Euclidean distance to the nominal path over every basic period.",
            "",
            "```",
            table,
            "```",
            "",
        ]
    )
    write_atomic(path, text)


def draw(out: Path, sc: Any, results: dict[str, Any], duration: float, seed: int) -> None:
    """``figure12.png`` from the run and ``figure12-simulated.png`` from the simulator."""
    from dualrate.references import Sinusoid
    from dualrate.reproduce import figures, lissajous

    period = None
    if isinstance(sc.reference, Sinusoid) and isinstance(sc.reference_y, Sinusoid):
        period = lissajous.path_period(sc.reference.frequency, sc.reference_y.frequency)
    last = list(results["x"])[-1]  # the last strategy's traces mark the losses
    lis = lissajous.Lissajous(results["x"], results["y"], period, results["x"][last].realisation)
    same = "the same on both axes" if sc.axes_network == "shared" else "each axis its own"
    title = f"over UDP: losses of the {last} run (dots), {same}"
    figures.close(
        figures.figure12(
            lis, out / "figure12.png", realisation_y=results["y"][last].realisation, title=title
        )
    )
    sim_sc = dataclasses.replace(sc, duration=duration)
    sim = lissajous.run(sim_sc, sim_sc.realise(seed))
    figures.close(figures.figure12(sim, out / "figure12-simulated.png"))


def run_axes(args: Any, sc: Any, strategies: list[str], prio: int) -> int:
    """The two-axis experiment of the command's ``args``; the exit code. Interrupted (SIGINT,
    SIGTERM), it writes the summary of the runs that finished, ``"complete": false``, as
    the one-axis experiment does."""
    from dualrate.commands.experiment import run_facts, run_options, run_summarised
    from dualrate.runtime.dashboard.options import experiment_dashboard
    from dualrate.runtime.experiment_axes import (
        local_priority,
        run_axes_experiment,
        summarise_axes,
    )
    from dualrate.scenarios.axes import axes_of

    out = Path(args.out)
    facts = run_facts(args, sc, prio, "locals' actuations", rt_priority_local=local_priority(prio))
    axes = axes_of(sc)
    dashboard = experiment_dashboard(args.dashboard, axes)
    got = run_summarised(
        lambda bar: run_axes_experiment(
            strategies, progress=bar, dashboard=dashboard, **run_options(args, out, prio)
        ),
        lambda runs: summarise_axes(runs, sc, axes)[0],
        facts,
        out,
        1 + len(strategies),
        lambda part: format_axes_table(part) if part.get("axes") else "",
    )
    if isinstance(got, int):
        return got
    summary, results = got
    seed = sc.seed if args.seed is None else args.seed
    draw(out, sc, results, args.duration, seed)
    table = format_axes_table(summary)
    write_report(out / "report.md", summary, table)
    print(table)
    print(f"wrote {out}/")
    return 0
