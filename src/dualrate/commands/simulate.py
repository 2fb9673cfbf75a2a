"""``dualrate simulate``: simulate nominal, DD-NP, DD-P and DI-P on one network realisation.

Simulate the dual-rate NCS at the basic period. Writes DIR/<strategy>.csv (t,r,y,u),
DIR/summary.json and DIR/response.png. The network realisation is drawn from the seed, or
replayed from --trace; with a noisy or quantised sensor (the scenario's [sensor]) the
sensor's draws always come from the seed (the scenario's, or --seed), so a trace replay
with --seed S sees the sensor draws of `simulate --seed S`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_folder, write_json

if TYPE_CHECKING:  # the engine is imported by run(), so that --help stays fast
    from dualrate.network.realisation import Realisation
    from dualrate.scenarios import Scenario
    from dualrate.simulate import SimulationResult


def register(sub: Any) -> None:
    p = opt.add_command(sub, __name__, __doc__, run)
    add_arguments(p)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``simulate`` (``demo`` parses its fixed command line with them)."""
    opt.add_scenario(p)
    opt.add_strategy(p)
    opt.add_seed(p, "seed of the network realisation and the sensor draws")
    opt.add_duration(p)
    p.add_argument(
        "--trace",
        default=None,
        help="replay a trace CSV k,lr_lost,rl_lost,tau (a noisy sensor's draws still come "
        "from --seed or the scenario's seed)",
    )
    p.add_argument("--reference", default=None, help="reference CSV t,r (linear interpolation)")
    p.add_argument(
        "--axis",
        choices=("x", "y"),
        default=None,
        help="simulate this axis of a [reference_y] scenario (y: the reference_y table), "
        "e.g. to replay the trace of that axis of `experiment --scenario lissajous`",
    )
    opt.add_variant(p)
    opt.add_out(p, "out/simulate")


def load_trace(path: str, sc: Scenario, n_periods: int) -> Realisation:
    """Read a trace and check it against the scenario's timing and the duration."""
    from dualrate.network.realisation import Realisation

    real = Realisation.read_csv(path)
    tm = sc.config.timing
    if len(real) < n_periods:
        raise InputError(path, "k", f"covers {len(real)} periods, the duration needs {n_periods}")
    bad = [k for k in range(len(real)) if not math.isnan(real.tau[k]) and real.tau[k] >= tm.NT]
    if bad:
        raise InputError(
            path, "tau", f"k = {bad[0]}: tau >= NT = {tm.NT:g} s, packets could be disordered"
        )
    tau = real.tau.copy()
    tau[~real.rl_lost] = (tau[~real.rl_lost] / tm.t).round() * tm.t
    return Realisation(real.lr_lost, real.rl_lost, tau)


def run(args: argparse.Namespace) -> int:
    from dualrate.references import Table
    from dualrate.scenarios import load_scenario
    from dualrate.sensing import sensor_noise
    from dualrate.simulate import simulate
    from dualrate.summary import summarise

    sc = opt.variant(args, load_scenario(args.scenario))
    if args.axis is not None:
        from dualrate.scenarios.axes import axis_scenario

        sc = axis_scenario(sc, args.axis)
    dur = opt.duration(args, sc)
    files = [*(f"{n}.csv" for n in opt.strategies(args)), "summary.json", "response.png"]
    check_folder(args.out, "--out", files)
    tm = sc.config.timing
    n_periods = math.ceil(tm.steps(dur) / tm.steps_per_period)
    reference = Table.read_csv(args.reference) if args.reference else None
    system = sc.system(reference=reference)
    if args.trace:
        real = load_trace(args.trace, sc, n_periods)
        if not sc.sensor.exact:  # the draws Scenario.realise gives the same seed
            seed = sc.seed if args.seed is None else args.seed
            real = real.with_noise(sensor_noise(seed, len(real)))
    else:
        real = sc.realise(args.seed, n_periods=n_periods)
    names = opt.strategies(args)
    out = Path(args.out)
    results: dict[str, SimulationResult] = {}
    for name in names:
        results[name] = simulate(system, name, real, duration=dur)
        results[name].to_csv(out / f"{name}.csv")
    summary = summarise(results, system.reference)
    write_json(out / "summary.json", summary)
    from dualrate.plotting import close, plot_responses

    title = f"{sc.name}: " + ", ".join(names)
    close(plot_responses(results, real, title=title, path=out / "response.png"))
    print(format_summary(summary))
    print(f"wrote {out}/")
    return 0


def format_summary(summary: dict[str, dict[str, float | None]]) -> str:
    """The summary as an aligned text table."""
    cols = ["E", "J1", "O", "J2", "IAE", "overshoot_pct", "settling_s"]
    lines = [f"{'strategy':<9}" + "".join(f"{c:>14}" for c in cols)]
    for name, row in summary.items():
        cells = []
        for c in cols:
            v = row.get(c)
            cells.append(f"{'-':>14}" if v is None else f"{v:>14.4g}")
        lines.append(f"{name:<9}" + "".join(cells))
    return "\n".join(lines)
