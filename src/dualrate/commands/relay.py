"""``dualrate relay``: a UDP relay that impairs the network in software (no ``tc netem``)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from typing import Any, TextIO

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_files


def register(sub: Any) -> None:
    p = sub.add_parser(
        "relay",
        help="relay UDP between locals and the remote, impairing both directions",
        description="Forward datagrams from locals (--listen) to the remote (--to) and the "
        "answers back, with the scenario's delay law split across the two links and its "
        "per-link losses, plus optional duplication, reordering and corruption. Runs until "
        "SIGINT/SIGTERM (or --duration), then exits 0. See docs/relay.md.",
    )
    p.add_argument("--listen", required=True, metavar="HOST:PORT", help="where locals send to")
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="the remote controller")
    p.add_argument(
        "--scenario", default="paper", help="built-in name or TOML file (default: paper)"
    )
    p.add_argument("--seed", type=int, default=None, help="seed (default: the scenario's)")
    p.add_argument(
        "--time-scale",
        type=opt.finite,
        default=1.0,
        metavar="F",
        help="wall-clock seconds per scenario second; every hold is multiplied by F (default 1)",
    )
    p.add_argument(
        "--split",
        type=opt.finite,
        default=0.5,
        metavar="F",
        help="share of each drawn round trip given to the lr link (default 0.5; 0 or 1 put "
        "the whole round-trip law on one link)",
    )
    p.add_argument(
        "--loss-model",
        choices=["scenario", "bernoulli", "gilbert-elliott"],
        default="scenario",
        help="scenario: each link's losses as the scenario has them, Bernoulli or "
        "Gilbert-Elliott (default); bernoulli: the same, refused unless they are Bernoulli; "
        "gilbert-elliott: the channel of --ge on both links",
    )
    p.add_argument(
        "--ge",
        default=None,
        metavar="p,r[,h[,k]]",
        help="Gilbert-Elliott probabilities as fractions (netem gemodel names; h = 0, k = 1 "
        "by default), capped at the scenario's M",
    )
    p.add_argument("--duplicate", type=opt.finite, default=0.0, metavar="PCT", help="percent")
    p.add_argument("--reorder", type=opt.finite, default=0.0, metavar="PCT", help="percent")
    p.add_argument(
        "--reorder-gap",
        type=opt.finite,
        default=None,
        metavar="S",
        help="hold of a reordered datagram, s of scenario time (default: NT + the link's max)",
    )
    p.add_argument("--corrupt", type=opt.finite, default=0.0, metavar="PCT", help="percent")
    p.add_argument(
        "--no-impairment", action="store_true", help="pass everything through (nominal run)"
    )
    p.add_argument(
        "--log", default=None, metavar="FILE", help="JSON line per decision (written as it goes)"
    )
    p.add_argument(
        "--stats",
        default=None,
        metavar="FILE",
        help='counters as JSON, rewritten every second with "complete": false, and at exit',
    )
    p.add_argument(
        "--duration", type=opt.finite, default=None, metavar="S", help="stop after S wall-clock s"
    )
    p.add_argument("--max-flows", type=int, default=64, help="most locals served (default 64)")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority 1-99 for the loop (default 0: normal scheduling)",
    )
    p.set_defaults(func=run)


def parse_ge(text: str) -> tuple[float, float, float, float]:
    """``p,r[,h[,k]]`` as fractions; h = 0 and k = 1 by default, as netem's gemodel.

    >>> parse_ge("0.1,0.4")
    (0.1, 0.4, 0.0, 1.0)
    """
    parts = [s.strip() for s in text.split(",")]
    if not 2 <= len(parts) <= 4:
        raise InputError("--ge", "ge", "expected p,r[,h[,k]]")
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise InputError("--ge", "ge", f"'{text}' has a value that is not a number") from None
    for name, v in zip("prhk", vals, strict=False):
        if not 0 <= v <= 1:
            raise InputError("--ge", name, f"{v:g} is not a probability in [0, 1]")
    vals += [0.0, 1.0][len(vals) - 2 :]
    return vals[0], vals[1], vals[2], vals[3]


def _check_options(args: argparse.Namespace) -> None:
    if not (args.time_scale > 0 and math.isfinite(args.time_scale)):
        raise InputError("--time-scale", "F", "must be a positive number")
    if not 0 <= args.split <= 1:
        raise InputError("--split", "F", "must be in [0, 1]")
    for name in ("duplicate", "reorder", "corrupt"):
        v = getattr(args, name)
        if not 0 <= v <= 100:
            raise InputError(f"--{name}", "PCT", "must be a percentage in [0, 100]")
    if args.reorder_gap is not None and not (
        args.reorder_gap > 0 and math.isfinite(args.reorder_gap)
    ):
        raise InputError("--reorder-gap", "S", "must be a positive number of seconds")
    if args.duration is not None and not args.duration > 0:
        raise InputError("--duration", "S", "must be positive")
    if args.max_flows < 1:
        raise InputError("--max-flows", "N", "must be at least 1")
    if not 0 <= args.rt_priority <= 99:
        raise InputError("--rt-priority", "priority", "must be in 0..99")
    if args.loss_model == "gilbert-elliott" and args.ge is None:
        raise InputError("--ge", "ge", "--loss-model gilbert-elliott needs --ge p,r[,h[,k]]")
    if args.ge is not None and args.loss_model != "gilbert-elliott":
        raise InputError("--ge", "ge", "only used with --loss-model gilbert-elliott")
    if args.no_impairment:
        extra = [
            o
            for o, on in (
                ("--duplicate", args.duplicate),
                ("--reorder", args.reorder),
                ("--corrupt", args.corrupt),
                ("--ge", args.ge),
                ("--reorder-gap", args.reorder_gap),
            )
            if on
        ]
        if extra:
            raise InputError("--no-impairment", "options", f"cannot be combined with {extra[0]}")
    check_files((args.log, "--log"), (args.stats, "--stats"))


def run(args: argparse.Namespace) -> int:
    from dualrate.network.loss import GilbertElliott
    from dualrate.runtime.impairment import DIRECTIONS, Impairment, link_impairments
    from dualrate.runtime.relay import Relay, parse_address
    from dualrate.runtime.syncer import PeriodicStats
    from dualrate.scenarios import load_scenario

    _check_options(args)
    listen = parse_address(args.listen, "--listen", allow_zero=True)
    remote = parse_address(args.to, "--to")
    sc = load_scenario(args.scenario)
    seed = sc.seed if args.seed is None else args.seed
    if args.no_impairment:
        imps = {d: Impairment.none() for d in DIRECTIONS}
    else:
        ge = parse_ge(args.ge) if args.ge is not None else None
        try:
            imps = link_impairments(
                sc,
                split=args.split,
                loss_model=args.loss_model,
                ge=ge,
                duplicate=args.duplicate,
                reorder=args.reorder,
                reorder_gap=args.reorder_gap,
                corrupt=args.corrupt,
            )
        except ValueError as exc:
            raise InputError(args.scenario, "network", str(exc)) from None
    log: TextIO | None = None
    if args.log is not None:
        log = open(args.log, "w")
    try:
        relay = Relay(
            listen,
            remote,
            imps,
            seed,
            time_scale=args.time_scale,
            log=log,
            max_flows=args.max_flows,
        )
    except InputError:
        if log is not None:
            log.close()
        raise
    stopped_by: signal.Signals | None = None

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stopped_by
        stopped_by = signal.Signals(signum)
        relay.stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    losses = args.loss_model
    if losses == "scenario":  # what the links have: "bernoulli", or "gilbert-elliott"
        kinds = {"gilbert-elliott" if isinstance(m, GilbertElliott) else "bernoulli"
                 for m in (sc.network.lr, sc.network.rl)}  # fmt: skip
        losses = "/".join(sorted(kinds))
    mode = "no impairment" if args.no_impairment else f"scenario {sc.name}, {losses}"
    print(
        f"dualrate relay: listening on {relay.address[0]}:{relay.address[1]}, forwarding to "
        f"{remote[0]}:{remote[1]} ({mode}, seed {seed}, time scale {args.time_scale:g})",
        flush=True,
    )
    from dualrate.runtime.realtime import enter_realtime

    sched = enter_realtime(args.rt_priority) if args.rt_priority else "normal"
    periodic = PeriodicStats(
        args.stats, lambda: {**relay.stats(), "scheduler": sched}, [] if log is None else [log]
    )
    # No planned end: a signal (or --duration) is how a relay ends, and its stats complete.
    reason = "error"
    try:
        relay.run(args.duration, tick=periodic.tick)
        reason = "stopped (--duration)" if stopped_by is None else f"stopped ({stopped_by.name})"
    finally:
        stats: dict[str, Any] = {**relay.stats(), "scheduler": sched}
        try:
            periodic.close(complete=reason != "error", reason=reason)
        finally:
            relay.close()
            if log is not None:
                log.close()
    c = {d: stats[d] for d in DIRECTIONS}
    print(
        f"dualrate relay: {stats['decisions']} decisions; "
        + "; ".join(
            f"{d}: {c[d]['received']} in, {c[d]['lost']} lost, {c[d]['sent']} sent"
            for d in DIRECTIONS
        ),
        file=sys.stderr,
    )
    for sig, handler in old.items():
        signal.signal(sig, handler)
    return 0
