"""``dualrate remote``: slow PI + prediction stage + packet generator for many plants over UDP."""

from __future__ import annotations

import argparse
import math
import signal
import socket
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_files
from dualrate.runtime.keys import add_key_arguments, key_from_args
from dualrate.strategies import STRATEGIES, get

if TYPE_CHECKING:
    from dualrate.runtime.remote import RemoteServer


def register(sub: Any) -> None:
    p = sub.add_parser(
        "remote",
        help="run the remote side (PI + prediction) over UDP until SIGINT/SIGTERM",
        description="Serve many plants on one UDP socket: answer each measurement at once, "
        "and send the estimated packet when a measurement is later than tau^lr_max.",
    )
    p.add_argument("--scenario", default="experiment", help="built-in name or TOML file")
    p.add_argument("--strategy", default="di-p", choices=list(STRATEGIES), help="default di-p")
    p.add_argument("--listen", required=True, help="HOST:PORT to bind (port 0: any free port)")
    add_key_arguments(p)
    p.add_argument(
        "--stats",
        default=None,
        help="statistics JSON: received, accepted, rejected by reason, applied, ...; "
        'rewritten every second with "complete": false, "reason": "running", and on every '
        'exit with "complete": true and how it stopped (SIGTERM included)',
    )
    p.add_argument("--time-scale", type=opt.finite, default=1.0, help="wall s per scenario s")
    p.add_argument(
        "--wait-lr",
        type=opt.finite,
        default=None,
        help="tau^lr_max, scenario s (default: the delay law's bound, at most NT/2)",
    )
    p.add_argument(
        "--max-wall",
        type=opt.finite,
        default=None,
        help="stop after this many wall s (default: no limit, until SIGINT/SIGTERM)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes, each on its own socket bound with SO_REUSEPORT to --listen: the "
        "kernel spreads the plants over them by their address (default 1)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority 1-99 for the loop (default 0: normal scheduling)",
    )
    p.add_argument(
        "--batch-window",
        type=_window,
        default="auto",
        metavar="MS|auto",
        help="wall ms to let the datagrams of a batch gather before answering them together "
        "(0: at once); every answer waits up to MS more, and a remote serving many plants "
        "spends less CPU per measurement. Default auto: NT/40 (at most a quarter of the "
        "waiting time), taken only while the remote is busy (a read found 4 or more "
        "datagrams waiting); one plant, or two axes, are answered at once",
    )
    p.add_argument(
        "--axes",
        default=None,
        help="serve the axes of a [reference_y] scenario, e.g. x,y: plant id 1 is the X axis "
        "(the reference), 2 the Y axis (reference_y); other plant ids get the X axis",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualrate.runtime.blackchannel import new_session
    from dualrate.runtime.local import stderr_line
    from dualrate.runtime.netaddr import parse_addr
    from dualrate.runtime.realtime import enter_realtime
    from dualrate.runtime.remote import RemoteServer, auto_window
    from dualrate.runtime.remote_plants import default_wait_lr
    from dualrate.runtime.remote_session import RemoteSession
    from dualrate.runtime.remote_workers import bind_group, run_workers
    from dualrate.runtime.signals import StopFlag
    from dualrate.runtime.syncer import PeriodicStats
    from dualrate.scenarios import load_scenario
    from dualrate.scenarios.axes import AXIS_PLANT_IDS, axis_scenario, parse_axes

    sc = load_scenario(args.scenario)
    strategy = get(args.strategy)
    axes = () if args.axes is None else parse_axes(args.axes, sc)
    systems = {AXIS_PLANT_IDS[a]: axis_scenario(sc, a).system() for a in axes}
    if not args.time_scale > 0:
        raise InputError("--time-scale", "time_scale", "must be positive")
    wait = default_wait_lr(sc.config, sc.network.delay.upper)
    if args.wait_lr is not None:
        if not 0 < args.wait_lr < sc.config.timing.NT:
            raise InputError("--wait-lr", "tau_lr_max", "must be in (0, NT)")
        wait = args.wait_lr
    if args.max_wall is not None and not args.max_wall > 0:
        raise InputError("--max-wall", "max_wall", "must be positive")
    key = key_from_args(args)
    if not 0 <= args.rt_priority <= 99:
        raise InputError("--rt-priority", "priority", "must be in 0..99")
    if args.workers < 1:
        raise InputError("--workers", "workers", "must be at least 1")
    wait_ms = 1e3 * wait * args.time_scale
    adaptive = args.batch_window == "auto"
    if adaptive:
        window = auto_window(sc.config.timing.NT * args.time_scale, wait * args.time_scale)
    elif 0 <= args.batch_window < wait_ms:
        window = args.batch_window / 1e3
    else:
        raise InputError(
            "--batch-window", "MS", f"must be in [0, {wait_ms:g}), below the waiting time (wall ms)"
        )
    check_files((args.stats, "--stats"))
    socks = bind_group(parse_addr(args.listen, "--listen"), args.workers, "--listen")
    stop = StopFlag().install()
    sched = enter_realtime(args.rt_priority)
    system = sc.system()
    max_wall = math.inf if args.max_wall is None else args.max_wall

    def serve(
        sock: socket.socket, stop: Callable[[], bool], tick: Callable[[], None] | None = None
    ) -> RemoteServer:
        session = RemoteSession(
            system,
            strategy,
            key,
            wait_lr=wait,
            session_id=new_session(),
            time_scale=args.time_scale,
            systems=systems,
            log=stderr_line,
        )
        server = RemoteServer(session, sock, window=window, adaptive=adaptive)
        if tick is not None:
            servers.append(server)
        try:
            server.run(stop, max_wall=max_wall, tick=tick)
        finally:
            sock.close()
        return server

    host, port = socks[0].getsockname()
    print(f"dualrate remote: listening on {host}:{port}", flush=True)
    if key is None:
        print("dualrate remote: --insecure: packets are NOT authenticated", file=sys.stderr)
    # The stats: one worker rewrites them as it runs; several are summed when they end.
    final: dict[str, Any] = {}
    servers: list[RemoteServer] = []

    def stats_of() -> dict[str, Any]:
        return dict(servers[0].stats() if servers else final, scheduler=sched)

    periodic = PeriodicStats(args.stats, stats_of) if args.stats else None
    tick = None if periodic is None or args.workers > 1 else periodic.tick
    # No planned end: a signal (or --max-wall) is how a remote ends, and its stats complete.
    reason = "error"
    try:
        if args.workers == 1:
            final = serve(socks[0], stop, tick).stats()
        else:
            final = run_workers(socks, serve, stop)
        reason = (
            "stopped (--max-wall)"
            if stop.signum is None
            else f"stopped ({signal.Signals(stop.signum).name})"
        )
    finally:
        if periodic is not None:
            periodic.close(complete=reason != "error", reason=reason)
    st = final.get("packets", {"recv_lr": 0, "sent_rl": 0})
    print(
        f"dualrate remote: {st['recv_lr']} measurements in, {st['sent_rl']} control packets out",
        file=sys.stderr,
    )
    if final.get("authentication_failed"):
        print(
            f"dualrate remote: authentication failed on {final['authentication_failed']} "
            "datagrams: wrong key?",
            file=sys.stderr,
        )
    return 0


def _window(text: str) -> float | str:
    """``--batch-window``: ``auto`` or a finite number of ms.

    >>> _window("auto"), _window("2.5")
    ('auto', 2.5)
    """
    return "auto" if text == "auto" else opt.finite(text)
