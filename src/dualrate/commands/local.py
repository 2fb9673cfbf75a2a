"""``dualrate local``: sensor, actuator and the plant (simulated, OPC UA or a driver) over UDP."""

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
        help="run the local side (sensor, actuator, plant I/O) over UDP",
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
    p.add_argument(
        "--plant-id",
        type=int,
        default=None,
        help="plant identifier (default 1; with --axis the axis's: x 1, y 2)",
    )
    p.add_argument(
        "--axis",
        choices=("x", "y"),
        default=None,
        help="run this axis of a [reference_y] scenario (y: the reference_y table)",
    )
    p.add_argument(
        "--start-at",
        type=float,
        default=None,
        help="CLOCK_MONOTONIC instant (s) of scenario time 0, so that the locals of several "
        "axes share one clock (default: as soon as the local is set up)",
    )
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
    g = p.add_argument_group("plant I/O (default: the scenario's [plant_io], whose default is sim)")
    g.add_argument(
        "--plant-io",
        default=None,
        metavar="sim|opcua|python:MODULE:CLASS",
        help="the simulated plant, an OPC UA server, or a class of yours built as CLASS(scenario)",
    )
    g.add_argument("--opcua-url", default=None, help="opc.tcp://HOST:PORT of the OPC UA server")
    g.add_argument(
        "--opcua-axis",
        default=None,
        metavar="NAME",
        help="the nodes of a twin's axis NAME: ns=2;s=dualrate.NAME.y, .u, .x (twin --axes)",
    )
    g.add_argument("--opcua-cert", default=None, help="client certificate (with --opcua-key)")
    g.add_argument("--opcua-key", default=None, help="client private key (with --opcua-cert)")
    g.add_argument(
        "--fail-safe",
        default=None,
        choices=("hold", "zero"),
        help="while the plant side fails: keep the last action, or write 0 when it is back",
    )
    add_dashboard_arguments(p)
    p.set_defaults(func=run)


def trace_path(log: str) -> Path:
    """Default trace file next to the log: ``run.csv`` -> ``run.trace.csv``."""
    p = Path(log)
    return p.with_name(p.stem + ".trace.csv")


def write_fine_log(path: str | Path, sc: Scenario, report: LocalReport, duration: float) -> None:
    """``t,r,y,u`` at every basic period, rebuilt exactly from the plant's actuation events
    (the writes that reached the device, through the scenario's plant)."""
    import numpy as np

    from dualrate.runtime.plant_io import write_trajectory_csv

    tm = sc.config.timing
    n = min(tm.steps(duration), len(report.records) * tm.steps_per_period)
    t = np.arange(n, dtype=np.float64) * tm.t
    write_trajectory_csv(path, sc.plant(), sc.reference, report.events, t)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from dualrate.runtime.blackchannel import new_session
    from dualrate.runtime.clock import ScaledClock
    from dualrate.runtime.dashboard.options import start_dashboard
    from dualrate.runtime.local import LocalNode, stderr_line
    from dualrate.runtime.local_session import LocalSession
    from dualrate.runtime.netaddr import connect_udp, parse_addr
    from dualrate.runtime.plant_select import guarded_plant, plant_config
    from dualrate.runtime.realtime import enter_realtime
    from dualrate.runtime.signals import StopFlag
    from dualrate.scenarios import load_scenario
    from dualrate.scenarios.axes import AXIS_PLANT_IDS, axis_scenario

    sc = load_scenario(args.scenario)
    if args.axis is not None:
        sc = axis_scenario(sc, args.axis)
    if args.plant_id is None:
        args.plant_id = 1 if args.axis is None else AXIS_PLANT_IDS[args.axis]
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
    io = plant_config(
        sc.plant_io,
        plant_io=args.plant_io,
        url=args.opcua_url,
        certificate=args.opcua_cert,
        private_key=args.opcua_key,
        fail_safe=args.fail_safe,
        opcua_axis=args.opcua_axis,
    )
    sock = connect_udp(addr, "--remote")
    plant = guarded_plant(sc, io, time_scale=args.time_scale, mono=time.monotonic, log=stderr_line)
    try:  # before t = 0: the start-up's limit, not the loop's deadline
        rest = plant.rest_reading(max(1.0, plant.deadline))
    except Exception as exc:
        plant.close()
        raise InputError("--plant-io", io.kind, f"no reading at start-up ({exc})") from None
    stop = StopFlag().install()
    if key is None:
        print("dualrate local: --insecure: packets are NOT authenticated", file=sys.stderr)
    session = LocalSession(
        sc.system(),
        strategy,
        key,
        duration=args.duration,
        session_id=new_session(),
        plant_id=args.plant_id,
        rest=(rest[0], rest[1] or None),  # no state read: the loop at rest
        seed=sc.seed if args.seed is None else args.seed,
        log=stderr_line,
    )
    dash = start_dashboard(args, session, scenario=sc.name)
    clock = ScaledClock(args.time_scale, time.monotonic() + 0.02)
    node = LocalNode(
        session,
        plant,
        sock,
        clock,
        observer=None if dash is None else dash.feed,
        start_at=args.start_at,
    )
    sched = enter_realtime(args.rt_priority)
    if args.start_at is not None and args.start_at <= time.monotonic():
        late = time.monotonic() - args.start_at
        raise InputError("--start-at", "start_at", f"the instant passed {late:.3f} s ago")
    try:
        node.run(stop)
    finally:
        sock.close()
        plant.close()
        report = node.report()
        stats = dict(
            report.stats,
            remote=f"{addr[0]}:{addr[1]}",
            scenario=sc.name,
            scheduler=sched,
            plant_io=io.kind,
        )
        Path(args.stats).write_text(json.dumps(stats, indent=2) + "\n")
        if dash is not None:
            dash.stop(args.dashboard_hold, stop)
    report.write_log(args.log)
    unknown = np.array([r.lr_lost is None for r in report.records], dtype=bool)
    report.realisation().write_csv(args.trace or trace_path(args.log), unknown_lr=unknown)
    if args.fine_log:
        write_fine_log(args.fine_log, sc, report, args.duration)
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
            f"{why}; the actuator ran on its fallback all along",
        )
    return 0
