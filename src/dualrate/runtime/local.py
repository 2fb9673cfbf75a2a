"""The local side's socket adapter: a :class:`~dualrate.runtime.local_session.LocalSession`,
a UDP socket, the plant and the monotonic clock.

:class:`LocalNode` only reads, calls, writes, sends and sleeps: it waits for the session's
next timer on an absolute deadline of the monotonic clock, serving the socket meanwhile
(``select`` with a microsecond timeout, then a short poll) so that a control packet is
handed to the session the moment it arrives, which gives the non-uniform pattern. It
writes the session's actions to the plant, samples the plant when the session asks, sends
the session's datagrams, and measures how late each scheduled actuation was applied.
Controller and plant math run in scenario time; :class:`~dualrate.runtime.clock.ScaledClock`
maps it to wall time (``--time-scale``).
"""

from __future__ import annotations

import math
import os
import select
import socket
import sys
import time
from collections.abc import Callable

from dualrate.nodes import Action
from dualrate.period import Event
from dualrate.runtime.clock import ScaledClock
from dualrate.runtime.local_session import LocalSession
from dualrate.runtime.plant_guard import GuardedPlant
from dualrate.runtime.plant_io import PlantIO
from dualrate.runtime.protocol import MAX_SIZE
from dualrate.runtime.records import LocalReport, LoopFigures, local_report


class LocalNode:
    """Runs a :class:`LocalSession` on a UDP socket connected to the remote (or a relay).

    Parameters
    ----------
    session : LocalSession
        The loop's logic; prime it with the plant's reading at rest (``plant.read(0.0)``).
    plant : PlantIO
        The plant (simulated or a hardware driver); one that is not a
        :class:`~dualrate.runtime.plant_guard.GuardedPlant` is guarded with no deadline,
        on the loop's thread (its failures are faults, its times are measured).
    sock : socket.socket
        A UDP socket connected to the remote (or to a relay in front of it).
    clock : ScaledClock
        Scenario time against the monotonic clock.
    lead : float
        Wall seconds between :meth:`run` being called and scenario time 0; :meth:`run`
        re-anchors ``clock.start`` there.
    start_at : float or None
        The monotonic instant of scenario time 0 instead (``--start-at``: the locals of two
        axes share one clock); :meth:`run` raises ``ValueError`` if it has passed.
    spin : float
        Wall seconds before each deadline from which the loop polls instead of sleeping.
    observer : callable or None
        Called with the node once per sensor period, after the period's measurement went
        out, and once at the end (the dashboard's
        :class:`~dualrate.runtime.dashboard.state.Feed`); it must not block.
    idle : callable or None
        Called as ``idle(rem, awaiting)`` while the loop waits, ``rem`` wall s before its
        next deadline, ``awaiting`` while the period's control packet has not come; returns
        whether it did some work (then it is called again). The
        :class:`~dualrate.runtime.journal.LocalJournal` writes the outputs there.
    """

    def __init__(
        self,
        session: LocalSession,
        plant: PlantIO | GuardedPlant,
        sock: socket.socket,
        clock: ScaledClock,
        *,
        lead: float = 0.01,
        spin: float = 0.0003,
        observer: Callable[[LocalNode], None] | None = None,
        start_at: float | None = None,
        idle: Callable[[float, bool], bool] | None = None,
    ) -> None:
        self.session = session
        self.plant = (
            plant
            if isinstance(plant, GuardedPlant)
            else GuardedPlant(plant, deadline=math.inf, mono=clock.mono)
        )
        self.sock = sock
        self.clock = clock
        self.lead = lead
        self.start_at = start_at
        self.spin = spin
        self.observer = observer
        self.idle = idle
        self._recv_at_begin = 0  # session.recv_rl at the period's start
        self.figures = LoopFigures(time_scale=clock.scale, pid=os.getpid())

    def _write(self, a: Action | None, now: float) -> None:
        if a is not None:
            self.plant.write(a.value, now)

    def _send(self) -> None:
        for data in self.session.datagrams_to_send(self.clock.now()):
            try:
                self.sock.send(data)
                self.figures.sent_lr += 1
            except OSError:
                self.figures.send_errors += 1

    def _drain(self, deadline: float) -> None:
        """Hand the waiting datagrams to the session while wall time is before ``deadline``
        (a deadline that passed is handled first: the packet waiting may be for the period
        that deadline begins)."""
        mono = self.clock.mono
        while mono() < deadline:
            try:
                data = self.sock.recv(MAX_SIZE + 1)
            except BlockingIOError:
                return
            except ConnectionRefusedError:
                self.figures.refused_icmp += 1  # ICMP port unreachable: no remote there
                continue
            except OSError:
                return
            now = self.clock.now()
            self._write(self.session.receive_datagram(data, now), now)

    def _serve_until(self, ts: float) -> float:
        """Serve arriving datagrams until scenario time ``ts``; returns its wall deadline."""
        deadline = self.clock.deadline(ts)
        mono = self.clock.mono
        while True:
            rem = deadline - mono()
            if rem <= 0:
                return deadline
            awaiting = self.session.recv_rl == self._recv_at_begin
            if self.idle is not None and self.idle(rem, awaiting):
                continue
            # Sleep until shortly before the deadline, then poll: a timer wakes late by
            # the kernel's slack and the scheduler's latency, a poll does not.
            ready, _, _ = select.select([self.sock], [], [], max(0.0, rem - self.spin))
            if ready:
                self._drain(deadline)

    def run(self, stop: Callable[[], bool] = lambda: False) -> LocalReport:
        """Run the session to its end or until ``stop()`` (checked before every event)."""
        session, fig = self.session, self.figures
        self.sock.setblocking(False)
        now = self.clock.mono()
        if self.start_at is not None and self.start_at <= now:
            raise ValueError(f"start_at: the instant passed {now - self.start_at:.3f} s ago")
        # scenario t = 0, after all set-up
        self.clock.start = now + self.lead if self.start_at is None else self.start_at
        t_wall0 = time.monotonic()
        fig.mono_start = self.clock.start
        try:
            while not stop() and (ts := session.get_timer()) is not None:
                deadline = self._serve_until(ts)
                now = self.clock.now()
                step = session.handle_timer(now)
                if step is None:
                    break
                self._write(step.action, now)
                if step.event != Event.TIMEOUT:  # after the write returned: I/O included
                    fig.lateness.append(time.monotonic() - deadline)
                if step.event == Event.BEGIN:
                    # Actuate first, then sample: the output at `now` does not depend on
                    # the action applied from `now`, and the actuation is not delayed.
                    # A reading missing (a plant fault) sends no measurement this period.
                    reading = self.plant.read(now)
                    if reading is not None:
                        session.measure(*reading)
                    self._send()
                    self._recv_at_begin = session.recv_rl
                    if self.observer is not None:
                        self.observer(self)
        finally:
            session.close()
            fig.wall = time.monotonic() - t_wall0
            fig.mono_end = time.monotonic()
            if self.observer is not None:
                self.observer(self)
        return self.report()

    def report(self) -> LocalReport:
        """What the run produced so far (also after an exception or a stop)."""
        self.figures.plant_io = self.plant.stats()
        return local_report(self.session, self.figures, self.plant.events)


def stderr_line(line: str) -> None:
    """Print one line to stderr at once (the sessions' log)."""
    print(line, file=sys.stderr, flush=True)
