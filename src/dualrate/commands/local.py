"""``dualrate local``: sensor, actuator and the plant (simulated, OPC UA or a driver) over UDP."""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_files
from dualrate.runtime.dashboard.options import add_dashboard_arguments
from dualrate.runtime.keys import add_key_arguments, key_from_args
from dualrate.strategies import STRATEGIES, get

READY = -math.inf
"""``--start-at -``: the instant comes on stdin once the local is set up."""


def _instant(text: str) -> float:
    """``--start-at``: a finite instant, or ``-`` (:data:`READY`)."""
    return READY if text == "-" else opt.finite(text)


def _instant_from_stdin(stop: Callable[[], bool]) -> float | None:
    """Say ``ready`` on stdout, then read the instant of scenario time 0 from stdin (the
    experiment that started the locals of several axes gives it once all are set up);
    ``None`` if ``stop()`` came first (a signal: the local then ends before it starts).

    The line is awaited with ``select``, ``stop()`` looked at every 0.1 s: a blocking
    ``readline`` is resumed after a signal's handler returns, so SIGTERM would not end it.
    """
    print("dualrate local: ready", flush=True)
    try:
        fd = sys.stdin.fileno()
    except (AttributeError, OSError, ValueError):  # no descriptor (replaced): read it as is
        return _instant_line(sys.stdin.readline())
    line = b""
    while not line.endswith(b"\n"):
        if stop():
            return None
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            part = os.read(fd, 64)
            if not part:
                break  # end of input: the line so far, if any
            line += part
    return _instant_line(line.decode(errors="replace"))


def _instant_line(line: str) -> float:
    try:
        return opt.finite(line.strip())
    except argparse.ArgumentTypeError as exc:
        raise InputError("--start-at", "stdin", str(exc)) from None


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
    p.add_argument("--duration", type=opt.finite, required=True, help="scenario seconds")
    p.add_argument("--time-scale", type=opt.finite, default=1.0, help="wall s per scenario s")
    p.add_argument(
        "--log", required=True, help="CSV, one row per sensor period (written as the run goes)"
    )
    p.add_argument(
        "--stats",
        required=True,
        help="JSON statistics: received, accepted, rejected by reason, applied by source, ... "
        '(rewritten every second while the run goes, with "complete": false and a "reason" '
        "until the run ends as planned)",
    )
    p.add_argument(
        "--trace",
        default=None,
        help="network trace CSV k,lr_lost,rl_lost,tau (default: LOG.trace.csv)",
    )
    p.add_argument(
        "--fine-log",
        default=None,
        help="also write t,r,y,u at the basic period t (CSV), the simulated plant's (--plant-io "
        "sim only)",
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
        type=_instant,
        default=None,
        help="CLOCK_MONOTONIC instant (s) of scenario time 0, so that the locals of several "
        "axes share one clock; '-': once set up, print 'dualrate local: ready' on stdout and "
        "read the instant from stdin (default: as soon as the local is set up)",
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
    add_dashboard_arguments(p, number=opt.finite)
    p.set_defaults(func=run)


def trace_path(log: str) -> Path:
    """Default trace file next to the log: ``run.csv`` -> ``run.trace.csv``."""
    p = Path(log)
    return p.with_name(p.stem + ".trace.csv")


def run(args: argparse.Namespace) -> int:
    from dualrate.runtime.blackchannel import new_session
    from dualrate.runtime.clock import ScaledClock
    from dualrate.runtime.dashboard.options import start_dashboard
    from dualrate.runtime.journal import LocalJournal
    from dualrate.runtime.local import LocalNode, stderr_line
    from dualrate.runtime.local_session import LocalSession
    from dualrate.runtime.netaddr import connect_udp, parse_addr
    from dualrate.runtime.plant_select import guarded_plant, plant_config
    from dualrate.runtime.realtime import enter_realtime
    from dualrate.runtime.records import local_stats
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
    if not 0 <= args.rt_priority <= 99:
        raise InputError("--rt-priority", "priority", "must be in 0..99")
    trace = args.trace or trace_path(args.log)
    check_files(
        (args.log, "--log"),
        (args.stats, "--stats"),
        (trace, "--trace"),
        (args.fine_log, "--fine-log"),
    )
    io = plant_config(
        sc.plant_io,
        plant_io=args.plant_io,
        url=args.opcua_url,
        certificate=args.opcua_cert,
        private_key=args.opcua_key,
        fail_safe=args.fail_safe,
        opcua_axis=args.opcua_axis,
    )
    if args.fine_log is not None and io.kind != "sim":
        raise InputError(
            "--fine-log",
            "plant_io",
            f"the fine log is the simulated plant's response; with --plant-io {io.kind} it "
            "would be the model's, not the plant's (the log has the plant's y at NT; a "
            "twin's --log, or simulate --trace with this run's trace, gives the model's)",
        )
    sock = connect_udp(addr, "--remote")
    plant = guarded_plant(sc, io, time_scale=args.time_scale, mono=time.monotonic, log=stderr_line)
    try:  # before t = 0: the start-up's limit, not the loop's deadline
        rest = plant.rest_reading(max(1.0, plant.deadline))
    except Exception as exc:
        plant.close()
        raise InputError("--plant-io", io.kind, f"no reading at start-up ({exc})") from None
    stop = StopFlag().install()
    dash = journal = None
    hold, reason = 0.0, "error"  # the page is held only once the loop has run
    try:  # also an error before the loop (a bad instant) leaves nothing open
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
        sched = enter_realtime(args.rt_priority)
        if args.start_at == READY:
            args.start_at = _instant_from_stdin(stop)
        node = LocalNode(
            session,
            plant,
            sock,
            clock,
            observer=None if dash is None else dash.feed,
            start_at=args.start_at,
        )
        if args.start_at is not None and args.start_at <= time.monotonic():
            late = time.monotonic() - args.start_at
            raise InputError("--start-at", "start_at", f"the instant passed {late:.3f} s ago")
        figures = node.figures
        journal = LocalJournal(
            args.log,
            trace,
            args.stats,
            lambda: dict(
                local_stats(session, figures),
                remote=f"{addr[0]}:{addr[1]}",
                scenario=sc.name,
                scheduler=sched,
                plant_io=io.kind,
            ),
            session.records,
            plant.events,
            fine=args.fine_log,
            plant=sc.plant(),
            reference=sc.reference,
            timing=sc.config.timing,
            steps=sc.config.timing.steps(args.duration),
        )
        node.idle = journal.idle
        hold = args.dashboard_hold
        node.run(stop)
        if stop.signum is not None:
            reason = f"interrupted ({signal.Signals(stop.signum).name})"
        elif len(session.records) == session.periods:
            reason = "finished"
    finally:
        sock.close()
        plant.close()
        if journal is not None:
            journal.close(complete=reason == "finished", reason=reason)
        if dash is not None:
            dash.stop(hold, stop)
    report = node.report()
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
