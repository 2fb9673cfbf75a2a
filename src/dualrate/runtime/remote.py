"""The remote side's socket adapter: a :class:`~dualrate.runtime.remote_session.RemoteSession`
on one UDP socket and the monotonic clock.

:class:`RemoteServer` only reads, calls, sends and sleeps: it waits on the socket until the
session's next deadline (``select``), reads every datagram waiting in the socket (until it
would block, at most :data:`READS` at a time), hands them to the session as one batch with
their senders' addresses and the monotonic time, sends what the session returns, and on an
expired deadline calls the session's timer.

Compute time per packet (``compute_ms``): the time of a batch, from the session's call to
the last datagram sent, divided by the datagrams in it, counted once per datagram (a batch
of ``n`` gives ``n`` samples of its time over ``n``); ``compute_timeout_ms`` the same per
estimated packet. ``cpu_s`` is the process's own CPU time (user + system) since the server
started, ``batches`` the batches' count, mean size, and how many were gathered by the window.

The batch window (``window``) lets the datagrams of a batch gather before they are read, so
that the vectorised call's fixed cost is shared by more of them: the socket is read at most
once a window (a datagram waiting less than a window after the last read waits for the
window's end), and every answer waits up to the window more. The window runs from the last
read, not from the end of its answers, so that a busy remote's reads stay a window apart
(a wait after the answers would add to their time, and the batch, the answers' time and the
wait would grow together). With ``adaptive`` (``dualrate remote``'s default) the window is
kept only while the remote is busy: after a read that found at least :data:`BUSY` datagrams
waiting, which a remote answering them one by one never does. A remote of one plant, or of
the two axes, reads one or two at a time and answers at once; one of thousands batches.
"""

from __future__ import annotations

import math
import os
import select
import socket
import time
from array import array
from collections import Counter
from collections.abc import Callable
from typing import Any

from dualrate.runtime.protocol import MAX_SIZE
from dualrate.runtime.remote_session import RemoteSession
from dualrate.runtime.stats import percentiles_ms

MAX_SAMPLES = 2_000_000
"""Compute-time samples kept for the statistics."""

READS = 4096
"""Datagrams read per wake-up, at most: then the expired waiting times have their turn."""

_TIMERS = 4  # batches of expired waiting times handled per wake-up, at most

BUSY = 4
"""Datagrams found waiting by one read from which an adaptive window is taken before the next."""


def auto_window(NT: float, wait: float) -> float:
    """The adaptive batch window (wall s) for a period ``NT`` and a waiting time ``wait`` (wall
    s): ``NT / 40``, at most a quarter of the waiting time.

    >>> auto_window(0.2, 0.08)
    0.005
    """
    return min(NT / 40, wait / 4)


class RemoteServer:
    """Runs a :class:`RemoteSession` on a bound UDP socket (session time: ``time.monotonic``).

    Parameters
    ----------
    session : RemoteSession
        The controllers of every plant.
    sock : socket.socket
        A bound UDP socket.
    window : float
        Wall seconds between two reads of the socket, at least (0: read at once). Every
        answer waits up to ``window`` more; the batches are larger, so that the vectorised
        call's fixed cost is shared by more measurements.
    adaptive : bool
        Take the window only after a read that found at least :data:`BUSY` datagrams.
    """

    def __init__(
        self,
        session: RemoteSession,
        sock: socket.socket,
        window: float = 0.0,
        adaptive: bool = False,
    ) -> None:
        if not window >= 0:
            raise ValueError("window: must be non-negative")
        self.session = session
        self.sock = sock
        self.window = window
        self.adaptive = adaptive
        self.windowed = 0
        self.compute = array("d")
        self.compute_timeout = array("d")
        self.errors: Counter[str] = Counter()
        self.batches = self.read = 0
        self._started = time.monotonic()
        self._cpu0 = time.process_time()

    def _send(self, now: float) -> int:
        """Send what the session returns; returns how many datagrams."""
        out = self.session.datagrams_to_send(now)
        for data, addr in out:
            try:
                self.sock.sendto(data, addr)
            except OSError:
                self.errors["send_errors"] += 1
        return len(out)

    def run(
        self,
        stop: Callable[[], bool],
        max_wall: float = math.inf,
        tick: Callable[[], None] | None = None,
    ) -> None:
        """Serve until ``stop()`` is true (checked at least every 0.2 s) or ``max_wall`` s;
        ``tick()`` is called at every wake-up (the periodic stats: it must not block)."""
        sock, session = self.sock, self.session
        sock.setblocking(False)
        recv = sock.recvfrom
        mono, perf = time.monotonic, time.perf_counter
        end = mono() + max_wall
        busy = not self.adaptive  # whether the next read waits for the window
        last = -math.inf  # when the socket was last read (perf)
        while not stop():
            now = mono()
            if now >= end:
                break
            timer = session.get_timer()
            timeout = 0.2 if timer is None else min(0.2, max(0.0, timer - now))
            ready, _, _ = select.select([sock], [], [], timeout)
            if ready:
                if self.window and busy and (rest := last + self.window - perf()) > 0:
                    time.sleep(rest)
                    self.windowed += 1
                last = perf()
                batch = []
                for _ in range(READS):
                    try:
                        batch.append(recv(MAX_SIZE + 1))
                    except BlockingIOError:
                        break
                    except OSError:
                        self.errors["recv_errors"] += 1
                        break
                if self.adaptive:
                    busy = len(batch) >= BUSY
                if batch:
                    t0 = perf()
                    now = mono()
                    session.receive_datagrams(batch, now)
                    self._send(now)
                    self.batches += 1
                    self.read += len(batch)
                    if len(self.compute) < MAX_SAMPLES:
                        n = len(batch)
                        self.compute.extend([(perf() - t0) / n] * n)
            now = mono()
            # A bounded batch of expired waits, then back to the socket: measurements that
            # are already queued must not be declared lost because the server is busy.
            for _ in range(_TIMERS):
                timer = session.get_timer()
                if timer is None or timer > now:
                    break
                t0 = perf()
                session.handle_timer(now)
                n = self._send(now)
                if n and len(self.compute_timeout) < MAX_SAMPLES:
                    self.compute_timeout.extend([(perf() - t0) / n] * n)
            if tick is not None:
                tick()

    def stats(self) -> dict[str, Any]:
        """The session's counters with the adapter's: compute time, errors, the process."""
        s = self.session.stats()
        packets = dict(s["packets"], **{k: self.errors[k] for k in ("send_errors", "recv_errors")})
        head = (
            *("received", "accepted", "rejected", "applied", "gaps", "insecure", "strategy"),
            *("sensing", "estimator"),
        )
        return {
            **{k: s[k] for k in head},
            "pid": os.getpid(),
            "session": s["session"],
            "wall_s": round(time.monotonic() - self._started, 3),
            "cpu_s": round(time.process_time() - self._cpu0, 3),
            "batches": {
                "n": self.batches,
                "mean": round(self.read / max(1, self.batches), 2),
                "windowed": self.windowed,
                "window_ms": round(self.window * 1e3, 3),
                "adaptive": self.adaptive,
            },
            "wait_lr_s": s["wait_lr_s"],
            "packets": packets,
            "sessions": s["sessions"],
            "replaced": s["replaced"],
            **{k: s[k] for k in ("refused", "authentication_failed", "fingerprint")},
            "compute_ms": percentiles_ms(self.compute),
            "compute_timeout_ms": percentiles_ms(self.compute_timeout),
            "plants": s["plants"],
        }
