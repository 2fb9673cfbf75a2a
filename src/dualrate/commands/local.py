"""``dualrate local``: sensor, actuator and a real-time simulated plant over UDP."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dualrate.errors import InputError
from dualrate.runtime.dashboard.options import add_dashboard_arguments
from dualrate.runtime.keys import add_key_arguments, key_from_args
from dualrate.strategies import STRATEGIES, get

if TYPE_CHECKING:  # the runtime is imported by run(), so that --help stays fast
    from dualrate.runtime.records import LocalReport
    from dualrate.scenarios import Scenario


def register(sub: Any) -> None:
    p = sub.add_parser(
        "local",
        help="run the local side (sensor, actuator, simulated plant) over UDP",
        description="Sample at NT, actuate at T on monotonic deadlines, apply control packets "
        "as they arrive. Writes the per-period log, the stats, and the network trace.",
    )
    p.add_argument("--scenario", default="experiment", help="built-in name or TOML file")
    p.add_argument("--strategy", default="di-p", choices=list(STRATEGIES), help="default di-p")
    p.add_argument("--remote", required=True, help="HOST:PORT of the remote (or of a relay)")
    add_key_arguments(p)
    p.add_argument("--duration", type=float, required=True, help="scenario seconds")
    p.add_argument("--time-scale", type=float, default=1.0, help="wall s per scenario s")
    p.add_argument("--log", required=True, help="CSV, one row per sensor period")
    p.add_argument(
        "--stats",
        required=True,
        help="JSON statistics: received, accepted, rejected by reason, applied by source, ... "
        "(written on every exit, SIGTERM included)",
    )
    p.add_argument(
        "--trace",
        default=None,
        help="network trace CSV k,lr_lost,rl_lost,tau (default: LOG.trace.csv)",
    )
    p.add_argument(
        "--fine-log", default=None, help="also write t,r,y,u at the basic period t (CSV)"
    )
    p.add_argument("--plant-id", type=int, default=1, help="plant identifier (default 1)")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the sensor's noise draws, as simulate's --seed (default: the scenario's)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority 1-99 for the loop (default 0: normal scheduling)",
    )
    add_dashboard_arguments(p)
    p.set_defaults(func=run)


def trace_path(log: str) -> Path:
    """Default trace file next to the log: ``run.csv`` -> ``run.trace.csv``."""
    p = Path(log)
    return p.with_name(p.stem + ".trace.csv")


def write_fine_log(path: str | Path, sc: Scenario, report: LocalReport, duration: float) -> None:
    """``t,r,y,u`` at every basic period, rebuilt exactly from the plant's actuation events."""
    import numpy as np

    from dualrate.runtime.plant_io import trajectory

    tm = sc.config.timing
    n = min(tm.steps(duration), len(report.records) * tm.steps_per_period)
    t = np.arange(n, dtype=np.float64) * tm.t
    y, u = trajectory(sc.plant(), report.events, t)
    r = np.array([sc.reference(float(v)) for v in t])
    with open(path, "w") as f:
        f.write("t,r,y,u\n")
        for row in zip(t, r, y, u, strict=True):
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from dualrate.runtime.blackchannel import new_session
    from dualrate.runtime.clock import ScaledClock
    from dualrate.runtime.dashboard.options import start_dashboard
    from dualrate.runtime.local import LocalNode, stderr_line
    from dualrate.runtime.local_session import LocalSession
    from dualrate.runtime.netaddr import connect_udp, parse_addr
    from dualrate.runtime.plant_io import SimulatedPlant
    from dualrate.runtime.realtime import enter_realtime
    from dualrate.runtime.signals import StopFlag
    from dualrate.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    strategy = get(args.strategy)
    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise InputError("--duration", "duration", "must be positive")
    if not args.time_scale > 0:
        raise InputError("--time-scale", "time_scale", "must be positive")
    if not 0 <= args.plant_id < 2**32:
        raise InputError("--plant-id", "plant_id", "must be in 0..2^32-1")
    key = key_from_args(args)
    addr = parse_addr(args.remote, "--remote")
    if addr[1] == 0:
        raise InputError("--remote", "address", "port 0 is not a remote")
    for opt in (args.log, args.stats):
        parent = Path(opt).parent
        if not parent.is_dir():
            raise InputError(opt, "file", f"folder {str(parent)!r} does not exist")
    if not 0 <= args.rt_priority <= 99:
        raise InputError("--rt-priority", "priority", "must be in 0..99")
    sock = connect_udp(addr, "--remote")
    stop = StopFlag().install()
    if key is None:
        print("dualrate local: --insecure: packets are NOT authenticated", file=sys.stderr)
    plant = SimulatedPlant(sc.plant())
    session = LocalSession(
        sc.system(),
        strategy,
        key,
        duration=args.duration,
        session_id=new_session(),
        plant_id=args.plant_id,
        rest=plant.read(0.0),
        seed=sc.seed if args.seed is None else args.seed,
        log=stderr_line,
    )
    dash = start_dashboard(args, session, scenario=sc.name)
    clock = ScaledClock(args.time_scale, time.monotonic() + 0.02)
    node = LocalNode(session, plant, sock, clock, observer=None if dash is None else dash.feed)
    sched = enter_realtime(args.rt_priority)
    try:
        node.run(stop)
    finally:
        sock.close()
        report = node.report()
        stats = dict(report.stats, remote=f"{addr[0]}:{addr[1]}", scenario=sc.name, scheduler=sched)
        Path(args.stats).write_text(json.dumps(stats, indent=2) + "\n")
        if dash is not None:
            dash.stop(args.dashboard_hold, stop)
    report.write_log(args.log)
    unknown = np.array([r.lr_lost is None for r in report.records], dtype=bool)
    report.realisation().write_csv(args.trace or trace_path(args.log), unknown_lr=unknown)
    if args.fine_log:
        write_fine_log(args.fine_log, sc, report, args.duration)
    refusal = report.stats["refusal"]
    if refusal is not None:
        print(f"dualrate local: {refusal['reason']}", file=sys.stderr)
        return 2
    if not report.stats["remote_answered"] and report.records:
        refused = report.stats["rejected"]
        why = (
            f" ({sum(refused.values())} datagrams refused: {', '.join(sorted(refused))})"
            if refused
            else ""
        )
        raise InputError(
            "--remote",
            "address",
            f"{addr[0]}:{addr[1]}: no control packet arrived in {len(report.records)} periods"
            f"{why}; the actuator ran on its fallback all along (is a remote there? it may "
            "hold another key)",
        )
    return 0
