"""The impairment relay's socket adapter: UDP sockets, sends on time, the decision log.

The relay sits between the locals (plants) and the remote controller::

    local A ──►┐                    ┌──► upstream socket A ──► remote
    local B ──►┤ listen socket      ├──► upstream socket B ──► remote
               └── (one port) ◄─────┴── answers, impaired, back to A or B

* A datagram on the **listen socket** from a new source address opens a *flow* of the
  sans-I/O :class:`~dualrate.runtime.relay_session.RelaySession` (its two impairers, seed
  ``seed + i`` for flow ``i``), and the relay creates an **upstream socket** for it (an
  ephemeral port on the listen host, connected to the remote). The remote therefore sees
  each plant as its own address, answers to it, and the relay knows from the socket which
  plant an answer belongs to, without reading the (opaque) payload.
* Datagrams on the listen socket from the remote's own address are dropped and counted
  (``unmapped``); the remote answers on the upstream sockets.

Timing: one thread, ``select.select`` (microsecond timeouts; the epoll/poll selectors and
asyncio round timeouts up to whole milliseconds) on the sockets, until the session's next
deadline on ``time.monotonic``. The loop wakes ``spin`` s before the earliest
deadline and busy-waits the rest, so sends leave within tens of microseconds of their
deadline on an idle machine; the lateness of every send is measured and reported in the stats.
"""

from __future__ import annotations

import errno
import json
import select
import socket
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from dualrate.errors import InputError
from dualrate.runtime.impairment import DIRECTIONS, Impairment
from dualrate.runtime.relay_session import Flow, RelaySession, Transmit

_DRAIN = 256  # datagrams read from one socket per wake-up, at most
_LATE_KEPT = 200_000  # lateness samples kept for the percentiles
_MAX_DATAGRAM = 65_535


def parse_address(text: str, option: str, *, allow_zero: bool = False) -> tuple[str, int]:
    """``HOST:PORT`` to ``(ipv4, port)``; raises :class:`InputError` naming ``option``.

    >>> parse_address("localhost:9000", "--to")
    ('127.0.0.1', 9000)
    >>> parse_address("9000", "--to")
    Traceback (most recent call last):
    ...
    dualrate.errors.InputError: --to: address: '9000' is not HOST:PORT
    """
    host, sep, port_text = text.rpartition(":")
    if not sep or not host or not port_text:
        raise InputError(option, "address", f"'{text}' is not HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise InputError(option, "port", f"'{port_text}' is not an integer") from None
    if not (0 if allow_zero else 1) <= port <= 65535:
        lo = 0 if allow_zero else 1
        raise InputError(option, "port", f"{port} is outside {lo}..65535")
    try:
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError):
        raise InputError(option, "host", f"'{host}' is not an IPv4 address or known name") from None
    return str(info[0][4][0]), port


def _fmt(addr: tuple[str, int]) -> str:
    return f"{addr[0]}:{addr[1]}"


class Relay:
    """A UDP relay that impairs each flow's two directions.

    Parameters
    ----------
    listen : (str, int)
        Address the locals send to (port 0: any free port; see :attr:`address`).
    remote : (str, int)
        The remote controller.
    impairments : dict
        ``{"lr": Impairment, "rl": Impairment}``.
    seed : int
        Flow ``i`` uses ``seed + i``.
    time_scale : float
        Wall-clock seconds per scenario second for every hold.
    log : text file or None
        Where to write one JSON line per decision (``None``: count only).
    max_flows : int
        Datagrams from further new sources are dropped and counted (``refused``).
    spin : float
        Busy-wait this long before each deadline, s.
    clock : callable
        Monotonic clock, s.

    Raises
    ------
    InputError
        The listen address cannot be bound (in use, not local).
    """

    def __init__(
        self,
        listen: tuple[str, int],
        remote: tuple[str, int],
        impairments: dict[str, Impairment],
        seed: int,
        *,
        time_scale: float = 1.0,
        log: TextIO | None = None,
        max_flows: int = 64,
        spin: float = 0.0003,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.session = RelaySession(impairments, seed, time_scale=time_scale, max_flows=max_flows)
        self.remote, self.log, self.spin, self.clock = remote, log, spin, clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(listen)
        except OSError as exc:
            self.sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise InputError("--listen", "port", f"{listen[1]} is already in use") from None
            raise InputError("--listen", "host", exc.strerror or "cannot bind") from None
        self.sock.setblocking(False)
        self.address: tuple[str, int] = self.sock.getsockname()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._upstream: dict[int, socket.socket] = {}  # by flow index
        self._by_fd: dict[int, Flow] = {}
        self._stopping = False
        self.sent = {d: Counter[str]() for d in DIRECTIONS}  # "sent", "send_errors"
        self.unmapped = 0
        self.recv_errors = 0
        self._late: list[float] = []
        self._late_sum = 0.0
        self._late_max = 0.0
        self._late_n = 0
        self._started = self.clock()

    # -- control -----------------------------------------------------------------------------

    def stop(self) -> None:
        """Ask :meth:`run` to return (safe to call from a signal handler)."""
        self._stopping = True
        try:
            self._wake_w.send(b"\0")
        except OSError:
            pass

    def close(self) -> None:
        """Close every socket."""
        for s in (*self._upstream.values(), self.sock, self._wake_r, self._wake_w):
            s.close()

    # -- the loop ----------------------------------------------------------------------------

    def run(self, duration: float | None = None, tick: Callable[[], None] | None = None) -> None:
        """Relay until :meth:`stop` is called or ``duration`` s have passed; ``tick()`` is
        called at every wake-up (the log's flush, the periodic stats: it must not block)."""
        end = None if duration is None else self.clock() + duration
        while not self._stopping:
            if tick is not None:
                tick()
            self._send_due()
            now = self.clock()
            if end is not None and now >= end:
                break
            timeout = 0.5
            timer = self.session.get_timer()
            if timer is not None:
                timeout = min(timeout, timer - now - self.spin)
            if end is not None:
                timeout = min(timeout, end - now)
            fds = [self.sock, self._wake_r, *self._upstream.values()]
            readable, _, _ = select.select(fds, [], [], max(timeout, 0.0))
            now = self.clock()
            for s in readable:
                if s is self._wake_r:
                    self._drain_wake()
                elif s is self.sock:
                    self._read_listen(now)
                else:
                    self._read_upstream(self._by_fd[s.fileno()], now)

    def _send_due(self) -> None:
        while (timer := self.session.get_timer()) is not None and timer <= self.clock() + self.spin:
            for tx in self.session.datagrams_to_send(timer):
                while self.clock() < tx.deadline:  # at most `spin` s
                    pass
                self._send(tx)

    def _send(self, tx: Transmit) -> None:
        try:
            if tx.direction == "lr":
                self._upstream[tx.flow.index].send(tx.data)
            else:
                self.sock.sendto(tx.data, tx.flow.peer)
        except OSError:
            self.sent[tx.direction]["send_errors"] += 1
            return
        late = self.clock() - tx.deadline
        self.sent[tx.direction]["sent"] += 1
        self._late_n += 1
        self._late_sum += late
        self._late_max = max(self._late_max, late)
        if len(self._late) < _LATE_KEPT:
            self._late.append(late)

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(64):
                pass
        except OSError:
            pass

    def _read_listen(self, now: float) -> None:
        for _ in range(_DRAIN):
            try:
                data, src = self.sock.recvfrom(_MAX_DATAGRAM)
            except BlockingIOError:
                return
            except OSError:
                self.recv_errors += 1
                return
            src = (src[0], src[1])
            if src == self.remote:
                self.unmapped += 1
                continue
            flow = self.session.flow(src)
            if flow is None:
                continue
            if flow.index not in self._upstream:
                self._open_upstream(flow)
            self._impair(flow, "lr", data, now)

    def _read_upstream(self, flow: Flow, now: float) -> None:
        for _ in range(_DRAIN):
            try:
                data = self._upstream[flow.index].recv(_MAX_DATAGRAM)
            except BlockingIOError:
                return
            except OSError:  # e.g. ICMP port unreachable while the remote is not up yet
                self.recv_errors += 1
                return
            self._impair(flow, "rl", data, now)

    def _open_upstream(self, flow: Flow) -> None:
        up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        up.bind((self.address[0], 0))
        up.connect(self.remote)
        up.setblocking(False)
        self._upstream[flow.index] = up
        self._by_fd[up.fileno()] = flow

    def _impair(self, flow: Flow, direction: str, data: bytes, now: float) -> None:
        decisions = self.session.receive_datagram(flow, direction, data, now)
        if self.log is not None:
            for d in decisions:
                self.log.write(json.dumps(self.session.log_record(flow, d)) + "\n")

    # -- results -----------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        """Counters of the run so far (what ``--stats`` writes)."""
        s = self.session
        late = np.array(self._late) * 1e3 if self._late else np.zeros(0)

        def direction(d: str) -> dict[str, int]:
            c = vars(s.counts[d])
            return {
                "received": c["received"],
                "lost": c["lost"],
                "sent": self.sent[d]["sent"],
                **{k: c[k] for k in ("duplicated", "reordered", "corrupted")},
                "send_errors": self.sent[d]["send_errors"],
            }

        return {
            "listen": _fmt(self.address),
            "to": _fmt(self.remote),
            "seed": s.seed,
            "time_scale": s.time_scale,
            "elapsed_s": round(self.clock() - self._started, 3),
            "flows": [
                {
                    "flow": f.index,
                    "peer": _fmt(f.peer),
                    "upstream": _fmt(self._upstream[f.index].getsockname()),
                }
                for f in s.flows.values()
            ],
            "decisions": s.decisions,
            **{d: direction(d) for d in DIRECTIONS},
            "unmapped": self.unmapped,
            "refused": s.refused,
            "recv_errors": self.recv_errors,
            "pending": s.pending,
            "late_ms": {
                "n": self._late_n,
                "mean": round(self._late_sum / self._late_n * 1e3, 4) if self._late_n else None,
                "p50": round(float(np.percentile(late, 50)), 4) if late.size else None,
                "p99": round(float(np.percentile(late, 99)), 4) if late.size else None,
                "max": round(self._late_max * 1e3, 4) if self._late_n else None,
            },
        }
