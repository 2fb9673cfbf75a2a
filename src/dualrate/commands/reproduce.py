"""``dualrate reproduce``: reproduce the paper's Tables 1-3 and Figures 6-9, 12 beside its values.

Write table1.json, table2.json, table3.json, beyond.json, sensing.json, figure6-9.png,
figure12.png, figure-velocity.png and report.md to DIR, and print the three tables beside the
paper's and the sensing table (the state against the position only, on the `experiment`
scenario's encoder).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dualrate.commands import _options as opt
from dualrate.outputs import check_folder, write_atomic, write_json

if TYPE_CHECKING:
    from dualrate.scenarios import Scenario
    from dualrate.simulate import SimulationResult

WORKER_MODULES = ("dualrate.reproduce.tables", "dualrate.reproduce.sensing")
"""Imported by the fork server before the workers are forked: every task's module."""

OUTPUTS = (
    *("table1.json", "table2.json", "table3.json", "beyond.json", "sensing.json", "report.md"),
    *(f"figure{n}.png" for n in (6, 7, 8, 9, 12)),
    "figure-velocity.png",
)
"""The files ``reproduce`` writes in ``--out``."""

SEED_COUNTS = (
    ("seeds", 100, 2, "Monte Carlo realisations for Table 1"),
    ("grid_seeds", 40, 1, "independent realisations per point of the p x M study"),
    ("mismatch_seeds", 10, 0, "realisations for the spread of Tables 2-3 (0 to skip)"),
    ("sensing_seeds", 100, 0, "realisations per case of the sensing table (0 to skip)"),
)
"""``(option, default, minimum, help)`` of the realisation counts."""


def register(sub: Any) -> None:
    p = opt.add_command(sub, __name__, __doc__, run)
    opt.add_out(p, "out/reproduce")
    for name, default, _, what in SEED_COUNTS:
        flag = "--" + name.replace("_", "-")
        p.add_argument(flag, type=int, default=default, help=f"{what} (default {default})")
    opt.add_scenario(p)
    p.add_argument(
        "--lissajous",
        default="lissajous",
        help="scenario with [reference_y] for Figure 12 (default: lissajous)",
    )
    p.add_argument(
        "--sensing-scenario",
        default="experiment",
        help="scenario whose [sensor] encoder the sensing table uses (default: experiment)",
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: up to 2)")


def _check(args: argparse.Namespace) -> None:
    for name, _, minimum, _ in SEED_COUNTS:
        opt.at_least(args, name, minimum)
    if args.workers is not None:
        opt.at_least(args, "workers")


def run(args: argparse.Namespace) -> int:
    _check(args)
    from dualrate.parallel import default_workers, in_background, start_workers
    from dualrate.reproduce import figures, lissajous, render, report, sensing, tables
    from dualrate.reproduce.bars import bars
    from dualrate.scenarios import load_scenario

    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str, t0: float) -> float:
        now = time.perf_counter()
        timings[name] = now - t0
        return now

    sc = load_scenario(args.scenario)
    lis_sc = load_scenario(args.lissajous)
    sens_sc = load_scenario(args.sensing_scenario) if args.sensing_seeds else None
    out = Path(args.out)
    check_folder(out, "--out", OUTPUTS)
    workers = default_workers() if args.workers is None else args.workers
    on_processes = workers > 1
    if on_processes:  # the fork server imports them while this process goes on
        start_workers(workers, preload=WORKER_MODULES)
    ref = sc.reference
    t0 = time.perf_counter()

    real = sc.realise()
    default = tables.run_default(sc, real, reference=ref)
    H = sc.config.horizon
    H1 = sc.config.M + 1
    default_h = tables.run_default(sc, real, H=H1, reference=ref)
    t0 = lap("default seeds", t0)

    # On processes the workers run the studies (nearly all the work) from here on, while
    # this process does its own serial part; on one worker they run in this process after
    # it, since their tasks would share its state.
    inputs = (args, sc, sens_sc, default, default_h, H1)
    studies = in_background(_studies, *inputs) if on_processes else None
    try:
        figures.close(figures.figure6(real, sc.network.delay, out / "figure6.png"))
        figures.close(
            figures.responses(
                {k: default[k] for k in ("nominal", "dd-np", "dd-p")},
                real,
                "Figure 7: nominal vs DD-NP vs DD-P",
                out / "figure7.png",
            )
        )
        figures.close(
            figures.responses(
                {k: default[k] for k in ("nominal", "di-p")},
                real,
                "Figure 8: nominal vs DI-P",
                out / "figure8.png",
            )
        )
        t0 = lap("figures 6-8", t0)

        mm = tables.mismatch(sc, real, reference=ref)
        t2, t3 = mm.table2(), mm.table3()
        fig9 = {"nominal": default["nominal"]}
        for i, j in ((1, 1), (2, 2)):
            res = mm.W[i][j]
            key = f"di-p q={mm.q[j]:g} r={mm.r[i]:g}"
            fig9[key] = res
        figures.close(
            figures.responses(
                fig9, real, "Figure 9: DI-P under plant/model mismatch", out / "figure9.png"
            )
        )
        t0 = lap("tables 2-3 + figure 9", t0)

        lis = lissajous.run(lis_sc)
        figures.close(figures.figure12(lis, out / "figure12.png"))
        u_max = max(float(abs(r.u).max()) for axis in (lis.x, lis.y) for r in axis.values())
        closure = lis.closure_error("nominal")
        t0 = lap("Lissajous", t0)

        if sens_sc is not None:
            figures.close(sensing.velocity_figure(sens_sc, out / "figure-velocity.png"))
            t0 = lap("velocity figure", t0)

        found, laps = _studies(*inputs) if studies is None else studies.wait()
    except BaseException:  # its tasks not started would keep the exit waiting
        if studies is not None:
            studies.cancel()
        raise
    timings.update(laps)
    if on_processes:
        t0 = lap("waiting for the studies (they ran beside the above)", t0)
    mband, fstudy, t1, t1h = found["mband"], found["fstudy"], found["t1"], found["t1h"]
    grid, donly, sens = found["grid"], found["donly"], found["sens"]
    if sens is not None:
        write_json(out / "sensing.json", _clean(sens))

    t1_json = t1.to_json()
    write_json(out / "table1.json", t1_json)
    write_json(out / "table2.json", t2)
    write_json(out / "table3.json", t3)
    timings["total"] = time.perf_counter() - t_start
    beyond = {
        "table1_H": {"H": H1, **t1h.to_json()},
        "grid": grid,
        "mismatch_band": {"seeds": args.mismatch_seeds, **(mband or {})},
        "filter_sensitivity": fstudy,
        "delay_only": donly,
        "lissajous": {
            "closure_m": closure,
            "u_max": u_max,
            "period_s": lis.period,
            "y_model": "X model (the paper identifies only the X axis)",
        },
        "timings_s": timings,
    }
    write_json(out / "beyond.json", _clean(beyond))
    inp = report.ReportInputs(
        scenario=sc.name,
        seed=sc.seed,
        table1=t1_json,
        table2=t2,
        table3=t3,
        table1_h=t1h.to_json(),
        H=H,
        H1=H1,
        grid=grid,
        mismatch_band=mband,
        mismatch_seeds=args.mismatch_seeds,
        reference=sc.choices.get("reference", repr(sc.reference)),
        lissajous_closure=closure,
        lissajous_u_max=u_max,
        choices=sc.choices,
        filter_study=fstudy,
        table1_p=getattr(sc.network.rl, "p", math.nan),
        table1_M=sc.config.M,
        delay_only=donly,
        timings=timings,
        lissajous_saturation=lis_sc.model.actuation.saturation,
    )
    md = report.markdown(inp)
    if sens is not None:
        md += "\n" + sensing.markdown(sens)
    write_atomic(out / "report.md", md)
    print(render.text_table1(t1_json))
    print()
    print(render.text_grid(t2, "E", "J3", "Table 2: accumulated error E_W and J3 of DI-P"))
    print()
    print(render.text_grid(t3, "O", "J4", "Table 3: overshoot deviation O_W and J4 of DI-P"))
    print()
    if sens is not None:
        print(sensing.text(sens))
        print()
    for b in bars(t1_json, t2, t3):
        print(f"bar {'met' if b.met else 'MISSED'}: {b.name}: {b.evidence}")
    print(f"wrote {out}/ in {timings['total']:.1f} s", file=sys.stderr)
    return 0


def _studies(
    args: argparse.Namespace,
    sc: Scenario,
    sens_sc: Scenario | None,
    default: dict[str, SimulationResult],
    default_h: dict[str, SimulationResult],
    H1: int,
) -> tuple[dict[str, Any], dict[str, float]]:
    """The Monte Carlo studies, each on the pool, and the time each took: on processes
    they run on a thread while ``run`` draws the figures and runs the serial tables."""
    from dualrate.reproduce import sensing, tables

    laps: dict[str, float] = {}
    t = time.perf_counter()

    def done(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        laps[name], t = now - t, now

    r: dict[str, Any] = {"mband": None, "sens": None}
    if args.mismatch_seeds:
        r["mband"] = tables.mismatch_band(
            sc, args.mismatch_seeds, workers=args.workers, progress="Tables 2-3 spread"
        )
    r["fstudy"] = tables.filter_sensitivity(sc, workers=args.workers)
    done("tables 2-3 spread and filter study")
    r["t1"] = t1 = tables.table1(sc, default, args.seeds, workers=args.workers, progress="Table 1")
    done("table 1 Monte Carlo")
    r["t1h"] = tables.table1(
        sc,
        default_h,
        args.seeds,
        H=H1,
        dd_np_from=t1.per_seed,
        workers=args.workers,
        progress=f"Table 1, H = {H1}",
    )
    done("table 1 with H = M + 1")
    r["grid"] = tables.grid(sc, args.grid_seeds, workers=args.workers, progress="p x M grid")
    r["donly"] = tables.delay_only(sc, min(5, args.seeds), workers=args.workers)
    done("p x M grid")
    if sens_sc is not None:
        r["sens"] = sensing.sensing_study(sens_sc, args.sensing_seeds, workers=args.workers)
        done("sensing table")
    return r, laps


def _clean(obj: Any) -> Any:
    """JSON-safe copy: NaN and inf become None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
