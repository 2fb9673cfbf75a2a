"""``dualrate twin``: the scenario's plant in real time behind an OPC UA server (a dry run
of a real rig, and the plant of ``experiment --plant-io opcua``)."""

from __future__ import annotations

import argparse
import gc
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError


def register(sub: Any) -> None:
    p = sub.add_parser(
        "twin",
        help="serve the scenario's plant in real time over OPC UA (a digital twin)",
        description="An OPC UA server with the documented nodes ns=2;s=dualrate.y (Double, m), "
        "dualrate.u (Double, c.a.u., writable) and dualrate.x (array of Double), integrating "
        "the scenario's real plant exactly between writes. Prints 'listening on URL' first; "
        "runs until SIGINT/SIGTERM or --duration.",
    )
    p.add_argument("--scenario", default="experiment", help="built-in name or TOML file")
    p.add_argument(
        "--listen", required=True, help="opc.tcp://HOST:PORT to bind (port 0: any free port)"
    )
    p.add_argument(
        "--axes",
        default=None,
        help="serve these axes of a [reference_y] scenario, e.g. x,y: nodes "
        "ns=2;s=dualrate.A.y, .u, .x per axis A (default: one axis, the plain ids)",
    )
    p.add_argument("--time-scale", type=opt.finite, default=1.0, help="wall s per scenario s")
    p.add_argument("--log", default=None, help="CSV t,u,y: one row per write (scenario s)")
    p.add_argument(
        "--duration",
        type=opt.finite,
        default=None,
        help="stop after this many scenario seconds of serving (default: until a signal)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority 1-99 for the server (default 0: normal scheduling)",
    )
    p.add_argument("--opcua-cert", default=None, help="server certificate (PEM/DER)")
    p.add_argument("--opcua-key", default=None, help="server private key (PEM)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualrate.runtime.opcua.twin import Twin, parse_url
    from dualrate.runtime.realtime import enter_realtime
    from dualrate.runtime.signals import StopFlag
    from dualrate.scenarios import load_scenario
    from dualrate.scenarios.axes import axis_scenario, parse_axes

    sc = load_scenario(args.scenario)
    axes = [("", sc.plant())]
    if args.axes is not None:
        axes = [(a, axis_scenario(sc, a).plant()) for a in parse_axes(args.axes, sc)]
    if not args.time_scale > 0:
        raise InputError("--time-scale", "time_scale", "must be positive")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise InputError("--duration", "duration", "must be positive")
    parse_url(args.listen)
    if args.log is not None and not Path(args.log).parent.is_dir():
        raise InputError(args.log, "file", f"folder {str(Path(args.log).parent)!r} does not exist")
    if (args.opcua_cert is None) != (args.opcua_key is None):
        raise InputError("--opcua-cert", "certificate", "give both --opcua-cert and --opcua-key")
    for path in (args.opcua_cert, args.opcua_key):
        if path is not None and not Path(path).is_file():
            raise InputError(path, "file", "does not exist")
    if not 0 <= args.rt_priority <= 99:
        raise InputError("--rt-priority", "priority", "must be in 0..99")
    twin = Twin(
        axes,
        listen=args.listen,
        time_scale=args.time_scale,
        log=args.log,
        certificate=args.opcua_cert,
        private_key=args.opcua_key,
    )
    stop = StopFlag().install()
    enter_realtime(args.rt_priority)  # before the server's thread starts: it inherits it
    try:
        url = twin.start()
    except OSError as exc:
        raise InputError("--listen", "address", f"{args.listen}: {exc.strerror or exc}") from None
    except RuntimeError as exc:
        twin.stop()
        raise InputError("--listen", "address", f"{args.listen}: {exc}") from None
    gc.collect()
    gc.freeze()  # the address space is built: a collection never scans it again
    print(f"dualrate twin: listening on {url}", flush=True)
    if args.opcua_cert is None:
        print(
            "dualrate twin: OPC UA without security (no --opcua-cert/--opcua-key)", file=sys.stderr
        )
    end = math.inf if args.duration is None else time.monotonic() + args.duration * args.time_scale
    try:
        while not stop() and time.monotonic() < end:
            time.sleep(0.05)
    finally:
        twin.stop()
    print(f"dualrate twin: {twin.writes} writes, {twin.reads} reads", file=sys.stderr)
    return 130 if stop.signum == signal.SIGINT else 0
