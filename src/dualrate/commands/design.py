"""``dualrate design``: recommend NT, M and H for a recorded network and write a scenario file.

Fit the trace (as fit-network does), choose N so that NT exceeds the chosen quantile of the
round trip (T fixed), M from the quantile of the loss runs and H = M + 1, write the scenario
with those keys and the fitted network changed, and estimate the J1 to expect by a short
Monte Carlo on the batch engine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.fit import LAWS
from dualrate.outputs import check_file

if TYPE_CHECKING:  # the engine is imported by run(), so that --help stays fast
    from dualrate.fit.design import Design
    from dualrate.scenarios import Scenario


def register(sub: Any) -> None:
    p = opt.add_command(sub, __name__, __doc__, run)
    p.add_argument("--trace", required=True, help="trace CSV k,lr_lost,rl_lost,tau")
    opt.add_scenario(p, None)
    p.add_argument(
        "--quantile", type=opt.finite, default=0.999, help="quantile to cover (default: 0.999)"
    )
    p.add_argument("--out", required=True, metavar="FILE.toml", help="scenario file to write")
    p.add_argument(
        "--min-N", dest="min_N", type=int, default=2, help="smallest N allowed (default: 2)"
    )
    p.add_argument(
        "--law", choices=LAWS, default="shifted-exponential", help="delay law of the design"
    )
    p.add_argument(
        "--seeds", type=int, default=20, help="Monte Carlo realisations for J1 (default: 20)"
    )
    opt.add_duration(p)
    p.add_argument("--no-em", action="store_true", help="skip the Baum-Welch fit")
    p.add_argument("--json", action="store_true", help="print the design as JSON")


def run(args: argparse.Namespace) -> int:
    from dualrate.commands.fit_network import fit_trace
    from dualrate.fit.design import recommend
    from dualrate.scenarios import load_scenario, read_document, write_scenario

    if not 0 < args.quantile < 1:
        raise InputError("--quantile", "quantile", "must be in (0, 1)")
    if args.min_N < 1:
        raise InputError("--min-N", "N", "must be a positive integer")
    opt.at_least(args, "seeds", 0)
    sc = load_scenario(args.scenario)
    opt.duration(args, sc)
    out = Path(args.out)
    check_file(out, "--out", make_folder=True)
    base, file = read_document(args.scenario)
    trace, fit = fit_trace(args.trace, em=not args.no_em)
    try:
        design = recommend(fit, trace, sc, quantile=args.quantile, min_N=args.min_N, law=args.law)
    except ValueError as exc:
        key, _, reason = str(exc).partition(": ")
        raise InputError(args.trace, key, reason) from None
    header = (
        f"Written by 'dualrate design' from the scenario {Path(file).name} and the trace "
        f"{Path(args.trace).name} (quantile {args.quantile:g}).\n"
        "The notes in [choices] named design_* say how each design number was chosen."
    )
    designed = write_scenario(out, design.scenario(sc, args.trace), base, header)
    j1: dict[str, Any] = {}
    if args.seeds > 0:
        notes = dict(designed.choices)
        j1["scenario"] = _j1(designed, args, None)
        notes["design_J1"] = (
            f"Expected J1 over {args.seeds} network realisations (seeds 0..{args.seeds - 1}) "
            "of this scenario, batch engine, median [5 %, 95 %]: " + _bands(j1["scenario"]) + "."
        )
        if fit.lr.em is not None and fit.rl.em is not None:
            j1["gilbert_elliott"] = _j1(designed, args, (fit.lr.em.model, fit.rl.em.model))
            notes["design_J1_gilbert_elliott"] = (
                "The same with the losses drawn from the EM Gilbert-Elliott fits of the trace "
                "(bursts kept, no cap) instead of the scenario's capped Bernoulli: "
                + _bands(j1["gilbert_elliott"])
                + "."
            )
        designed = write_scenario(out, dataclasses.replace(designed, choices=notes), base, header)
    if args.json:
        print(json.dumps({"design": design.to_dict(), "expected_J1": j1}, indent=2))
    else:
        print(format_design(design, sc.config.timing.N, sc.config.M, sc.config.horizon, j1))
        print(f"wrote {out}")
    return 0


def _j1(sc: Scenario, args: argparse.Namespace, losses: Any) -> dict[str, dict[str, float]]:
    from dualrate.fit.expected import expected_j1

    est = expected_j1(sc, args.seeds, duration=args.duration, progress=True, losses=losses)
    return {k: {"median": v.median, "p5": v.p5, "p95": v.p95} for k, v in est.items()}


def format_design(design: Design, N0: int, M0: int, H0: int, j1: dict[str, Any]) -> str:
    """A readable report of the design against the scenario's own numbers."""
    from dualrate.scenarios.writer import delay_table

    lines = [
        f"design for quantile {design.quantile:g} (T = {design.T:g} s kept)",
        f"  round trip tau_q = {design.tau_q * 1e3:.2f} ms ({design.tau_q_source}); "
        f"NT must exceed it: N >= {design.N_min}",
        f"  N  = {design.N}  (NT = {design.NT:g} s; scenario had N = {N0})",
        f"  M  = {design.M}  (lr {design.M_sources['lr']}; rl {design.M_sources['rl']}; "
        f"scenario had M = {M0})",
        f"  H  = {design.H}  (M + 1; scenario had H = {H0})",
        "  delay law: " + ", ".join(f"{k} = {v}" for k, v in delay_table(design.delay).items()),
        "  losses: "
        + ", ".join(
            f"{k} p = {v.p:g} (cap {v.max_consecutive})"
            for k, v in (("lr", design.lr), ("rl", design.rl))
        ),
    ]
    for key, label in (
        ("scenario", "scenario's capped Bernoulli losses"),
        ("gilbert_elliott", "Gilbert-Elliott (EM) losses"),
    ):
        if key in j1:
            lines.append(f"  expected J1, {label}, median [5 %, 95 %]: {_bands(j1[key])}")
    return "\n".join(lines)


def _bands(est: dict[str, dict[str, float]]) -> str:
    return "; ".join(
        f"{k} {v['median']:.1f} [{v['p5']:.1f}, {v['p95']:.1f}] %" for k, v in est.items()
    )
