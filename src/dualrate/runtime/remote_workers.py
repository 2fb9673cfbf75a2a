"""``dualrate remote --workers N``: N processes, each a remote on its own socket.

Every worker's socket is bound with ``SO_REUSEPORT`` to the same address and port
(:func:`bind_group`); the kernel spreads the datagrams over them. For UDP it picks the
socket by a hash of the 4-tuple (source address and port, destination address and port),
so all the datagrams of one plant (one local, one source port) reach the same worker as
long as the group does not change: a plant's controller state lives in one worker, and
no worker needs another's. :func:`run_workers` forks the workers, waits, stops them all on
SIGINT or SIGTERM (a worker also stops when its parent dies) and gathers their statistics:
per worker, and summed (:func:`merge_stats`).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import tempfile
import time
import traceback
from array import array
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dualrate.runtime.netaddr import bind_udp
from dualrate.runtime.remote import RemoteServer
from dualrate.runtime.stats import percentiles_ms

Serve = Callable[[socket.socket, Callable[[], bool]], RemoteServer]
"""Runs one worker's server on its socket until the stop callable is true; returns it."""

_KILL_AFTER_S = 10.0
"""Seconds a worker has to exit after SIGTERM before it is killed."""


def bind_group(addr: tuple[str, int], n: int, option: str) -> list[socket.socket]:
    """``n`` UDP sockets bound with ``SO_REUSEPORT`` to ``addr`` (port 0: the port the
    first one got, for all)."""
    socks: list[socket.socket] = []
    try:
        for _ in range(n):
            port = socks[0].getsockname()[1] if socks else addr[1]
            socks.append(bind_udp((addr[0], port), option, reuse_port=True))
    except BaseException:
        for s in socks:
            s.close()
        raise
    return socks


def _die_with_parent() -> None:
    """Ask the kernel for SIGTERM when the parent dies (Linux ``PR_SET_PDEATHSIG``)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # the worker still checks its parent in its loop


def _worker(sock: socket.socket, serve: Serve, stop: Callable[[], bool], out: Path) -> None:
    parent = os.getppid()
    _die_with_parent()
    server = serve(sock, lambda: stop() or os.getppid() != parent)
    stats = server.stats()
    out.with_suffix(".json").write_text(json.dumps(stats))
    with out.with_suffix(".compute").open("wb") as f:
        server.compute.tofile(f)
    with out.with_suffix(".timeout").open("wb") as f:
        server.compute_timeout.tofile(f)


def run_workers(socks: list[socket.socket], serve: Serve, stop: Callable[[], bool]) -> dict:
    """Fork one worker per socket, each running ``serve``; wait until ``stop()`` (the
    parent's SIGINT/SIGTERM flag, installed before) or until every worker has ended; stop
    them (SIGTERM, then SIGKILL after :data:`_KILL_AFTER_S`) and return the merged stats."""
    tmp = Path(tempfile.mkdtemp(prefix="dualrate-remote-"))
    pids: list[int] = []
    for i, sock in enumerate(socks):
        pid = os.fork()
        if pid == 0:  # the worker
            code = 1
            try:
                for other in socks:
                    if other is not sock:
                        other.close()
                _worker(sock, serve, stop, tmp / f"w{i}")
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        pids.append(pid)
    for sock in socks:
        sock.close()
    live = set(pids)
    while live and not stop():
        time.sleep(0.05)
        live = {p for p in live if os.waitpid(p, os.WNOHANG) == (0, 0)}
    for p in live:
        _signal(p, signal.SIGTERM)
    end = time.monotonic() + _KILL_AFTER_S
    while live:
        if time.monotonic() > end:
            for p in live:
                _signal(p, signal.SIGKILL)
        time.sleep(0.02)
        live = {p for p in live if os.waitpid(p, os.WNOHANG) == (0, 0)}
    parts, compute, timeout = [], array("d"), array("d")
    for i in range(len(socks)):
        f = tmp / f"w{i}.json"
        if not f.exists():
            continue  # a worker that failed: its figures are lost, the others' stand
        parts.append(json.loads(f.read_text()))
        compute.frombytes((tmp / f"w{i}.compute").read_bytes())
        timeout.frombytes((tmp / f"w{i}.timeout").read_bytes())
    for f in tmp.iterdir():
        f.unlink()
    tmp.rmdir()
    return merge_stats(parts, compute, timeout)


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def merge_stats(parts: list[dict], compute: array, compute_timeout: array) -> dict[str, Any]:
    """The workers' statistics summed, in the shape of one remote's, with ``workers``: each
    worker's own (``plants``: how many). The compute-time percentiles are over every worker's
    samples (``compute``, ``compute_timeout``, seconds).

    >>> one = {"received": 2, "rejected": {"tag": 1}, "packets": {"recv_lr": 1},
    ...        "batches": {"n": 2, "mean": 1.0}, "plants": {"1:5": {"recv_lr": 1}},
    ...        "pid": 10, "session": 7}
    >>> m = merge_stats([one, dict(one, pid=11, plants={"2:5": {"recv_lr": 1}})],
    ...                 array("d", [0.001]), array("d"))
    >>> m["received"], m["rejected"], m["packets"], sorted(m["plants"]), len(m["workers"])
    (4, {'tag': 2}, {'recv_lr': 2}, ['1:5', '2:5'], 2)
    """
    if not parts:
        return {"workers": []}
    out: dict[str, Any] = dict(parts[0])
    for key, value in parts[0].items():
        if isinstance(value, bool) or key in ("pid", "session", "wall_s", "wait_lr_s"):
            continue
        if isinstance(value, int | float):
            out[key] = round(sum(p[key] for p in parts), 3)
        elif (
            isinstance(value, dict)
            and key not in ("plants", "batches")
            and all(isinstance(v, int) for v in value.values())
        ):
            total: Counter[str] = Counter()
            for p in parts:
                total.update(p[key])
            out[key] = dict(sorted(total.items())) if key == "rejected" else dict(total)
    out["pid"] = os.getpid()
    out["session"] = [p["session"] for p in parts]
    out["wall_s"] = max(p.get("wall_s", 0.0) for p in parts)
    n = sum(p["batches"]["n"] for p in parts)
    read = sum(p["batches"]["n"] * p["batches"]["mean"] for p in parts)
    windowed = sum(p["batches"].get("windowed", 0) for p in parts)
    out["batches"] = dict(parts[0]["batches"], n=n, mean=round(read / max(1, n), 2))
    out["batches"]["windowed"] = windowed
    out["compute_ms"] = percentiles_ms(compute)
    out["compute_timeout_ms"] = percentiles_ms(compute_timeout)
    out["plants"] = {k: v for p in parts for k, v in p["plants"].items()}
    out["workers"] = [dict(p, plants=len(p["plants"])) for p in parts]
    return out
