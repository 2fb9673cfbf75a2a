"""The ``--dashboard`` options of ``dualrate local`` and ``dualrate experiment``.

``--dashboard [HOST:]PORT`` serves the live page at ``http://HOST:PORT/`` (host 127.0.0.1 by
default; the page has no authentication: keep it on loopback). ``local`` starts the server
before the run (:func:`start_dashboard`: a port in use is one line and exit 2);
``experiment`` hands the address to each run's local in turn (:func:`experiment_dashboard`),
so the page shows the run going on, labelled with its strategy; with two axes the local of
the i-th axis serves on ``PORT + i`` (:func:`axis_dashboard`), labelled with its axis too.
aiohttp is imported only here, when a dashboard is asked for.

>>> parse_dashboard("8765"), parse_dashboard("127.0.0.1:0")
(('127.0.0.1', 8765), ('127.0.0.1', 0))
"""

from __future__ import annotations

import argparse
import errno
import os
import socket
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from dualrate.errors import InputError
from dualrate.runtime.netaddr import parse_addr

if TYPE_CHECKING:
    from dualrate.runtime.dashboard.server import DashboardServer
    from dualrate.runtime.local_session import LocalSession

OPTION = "--dashboard"


def add_dashboard_arguments(
    p: argparse.ArgumentParser,
    *,
    local: bool = True,
    number: Callable[[str], float] = float,
) -> None:
    """``--dashboard [HOST:]PORT``; for ``local`` also ``--dashboard-hold`` (parsed with
    ``number``: the commands' ``finite``) and ``--dashboard-label``."""
    p.add_argument(
        OPTION,
        default=None,
        metavar="[HOST:]PORT",
        help="serve a live web page of the run at http://HOST:PORT/ (host 127.0.0.1 by "
        "default; JSON at /api/state)"
        + ("" if local else "; every run serves it in turn, so PORT must not be 0"),
    )
    if local:
        p.add_argument(
            "--dashboard-hold",
            type=number,
            default=0.0,
            metavar="S",
            help="keep serving the page S wall seconds after the run (default 0)",
        )
        p.add_argument(
            "--dashboard-label", default=None, help="the page's title (default: the strategy)"
        )


def parse_dashboard(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> ``(ipv4, port)``; the host is 127.0.0.1 when only a port is given."""
    return parse_addr(f"127.0.0.1:{text}" if text.isdigit() else text, OPTION)


def run_facts(
    session: LocalSession, *, scenario: str, time_scale: float, label: str | None
) -> dict[str, Any]:
    """What the page says about the run (``run`` in ``/api/state``)."""
    cfg = session.config
    tm = cfg.timing
    return {
        "label": label or f"dualrate local: {session.strategy.name}",
        "strategy": session.strategy.name,
        "kind": session.actuator.kind,
        "scenario": scenario,
        "T": tm.T,
        "N": tm.N,
        "NT": tm.NT,
        "t": tm.t,
        "horizon": cfg.horizon,
        "fallback": cfg.fallback,
        "time_scale": time_scale,
        "periods_total": session.periods,
        "duration": session.periods * tm.NT,
        "plant_id": session.plant_id,
        "session": str(session.session_id),  # 64 bits: more than a JavaScript number holds
        "pid": os.getpid(),
        "insecure": session.key is None,
    }


def _bind_error(addr: tuple[str, int], exc: OSError) -> InputError:
    if exc.errno == errno.EADDRINUSE:
        return InputError(OPTION, "port", f"{addr[0]}:{addr[1]} is already in use")
    return InputError(OPTION, "address", f"{addr[0]}:{addr[1]}: {exc.strerror or exc}")


def start_dashboard(
    args: argparse.Namespace, session: LocalSession, *, scenario: str
) -> DashboardServer | None:
    """The server of ``local --dashboard``, started (``None`` without the option).

    With ``--rt-priority P`` the server thread runs at ``SCHED_FIFO`` priority 1, below the
    loop: it then cannot be preempted by other processes while it holds the interpreter
    lock, which would hold the loop up too.

    Raises :class:`~dualrate.errors.InputError` for a bad address, a port in use, a negative
    ``--dashboard-hold`` or a missing ``dashboard`` extra.
    """
    if args.dashboard is None:
        return None
    addr = parse_dashboard(args.dashboard)
    if not args.dashboard_hold >= 0:
        raise InputError("--dashboard-hold", "hold", "must be at least 0")
    try:
        from dualrate.runtime.dashboard.server import DashboardServer
    except ImportError as exc:
        raise InputError(
            OPTION, "dashboard", f"needs the 'dashboard' extra ({exc.name} is not installed)"
        ) from None
    facts = run_facts(
        session, scenario=scenario, time_scale=args.time_scale, label=args.dashboard_label
    )
    try:
        server = DashboardServer(facts, priority=1 if args.rt_priority > 0 else 0)
    except FileNotFoundError as exc:
        raise InputError(OPTION, "dashboard", str(exc)) from None
    try:
        host, port = server.start(*addr)
    except OSError as exc:
        raise _bind_error(addr, exc) from None
    print(f"dualrate local: dashboard on http://{host}:{port}/", file=sys.stderr, flush=True)
    return server


def experiment_dashboard(text: str | None, axes: Sequence[str] = ()) -> str | None:
    """``experiment --dashboard``: the ``HOST:PORT`` every run's local serves on, checked
    free now (``None`` without the option). With two ``axes`` the local of the i-th axis
    serves on ``PORT + i``, and every one of those ports is checked."""
    if text is None:
        return None
    host, port = parse_dashboard(text)
    if port == 0:
        raise InputError(OPTION, "port", "0: the runs serve one after another on one port")
    ports = [port + i for i in range(max(1, len(axes)))]
    if ports[-1] > 65535:
        raise InputError(OPTION, "port", f"{port}: the axes take {len(ports)} ports from it")
    for p in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, p))
            except OSError as exc:
                raise _bind_error((host, p), exc) from None
    if axes:
        pairs = zip(axes, ports, strict=True)
        where = ", ".join(f"axis {a} on http://{host}:{p}/" for a, p in pairs)
        if len(axes) > 1:
            where += f", both on http://{host}:{ports[0]}/axes?peer=http://{host}:{ports[-1]}/"
    else:
        where = f"on http://{host}:{port}/"
    print(f"dualrate experiment: dashboard {where} (each run in turn)", file=sys.stderr, flush=True)
    return f"{host}:{port}"


def axis_dashboard(dashboard: str, i: int) -> str:
    """The ``HOST:PORT`` of the i-th axis's local: ``PORT + i``.

    >>> axis_dashboard("127.0.0.1:8765", 1)
    '127.0.0.1:8766'
    """
    host, _, port = dashboard.rpartition(":")
    return f"{host}:{int(port) + i}"
