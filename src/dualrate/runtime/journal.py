"""The local side's outputs written as the run goes, so that a crash leaves them whole.

:class:`LocalJournal` reads the periods the session closed so far and, in the socket
adapter's waits (:meth:`LocalJournal.idle`), writes for each one a complete row of the log
(``k,t,r,y,source,tau,lr_lost,rl_lost``) and of the trace (``k,lr_lost,rl_lost,tau``) as soon
as it closed, and its rows of the fine log (``t,r,y,u`` at the basic period, from the
simulated plant's actuation events of that period: :class:`FineLog`) in a wait long enough
for them, at the latest once the next period closed too. Every file is flushed after each
write and fsynced every ``sync_every`` wall seconds; the stats JSON is written atomically as
the journal opens, and again at that interval, with ``"complete": false, "reason":
"running"``. After a SIGKILL the log
and the trace hold every period but the current one (and, within microseconds of a period's
end, the one just closed), the fine log its first whole periods (every one but the last one
or two when the local had waits for them: a starved local's lags more), and all parse.

A period's row is final when the period closes: the actuator takes a control packet of
period k only during period k (an older one is refused as late), so the record's ``tau``,
``rl_lost`` and ``lr_lost`` (which the control packet reports) cannot change afterwards;
``lr_lost`` is empty when the control packet was lost too, as at the end of a run.

Examples
--------
>>> import io
>>> from dualrate.runtime.records import PeriodRecord
>>> r = PeriodRecord(k=0, t=0.0, r=0.05, y=0.001, source="actual", tau=0.012,
...                  lr_lost=False, rl_lost=False)
>>> trace_row(r)
'0,0,0,0.012000\\n'
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from dualrate.config import Timing
from dualrate.network.realisation import TRACE_COLUMNS
from dualrate.plant import Plant
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.runtime.records import LOG_COLUMNS, PeriodRecord, log_row
from dualrate.runtime.syncer import Syncer, stats_text

FINE_COLUMNS = ("t", "r", "y", "u")


def trace_row(r: PeriodRecord) -> str:
    """One line of the trace (``k,lr_lost,rl_lost,tau``; an unknown ``lr_lost`` is empty),
    as :meth:`Realisation.write_csv <dualrate.network.realisation.Realisation.write_csv>`
    writes it."""
    lr = "" if r.lr_lost is None else str(int(r.lr_lost))
    tau = "" if r.rl_lost or math.isnan(r.tau) else f"{r.tau:.6f}"
    return f"{r.k},{lr},{int(r.rl_lost)},{tau}\n"


class FineLog:
    """``t,r,y,u`` at every basic period, one sensor period at a time.

    The same exact integration as :func:`~dualrate.runtime.plant_io.trajectory` (a plant at
    rest driven by the actuation events, read on the grid ``i t``), kept from one period to
    the next: the rows are the numbers ``trajectory`` gives for the whole run.

    Parameters
    ----------
    f : text file
        Where the rows go (the header is written here).
    plant : Plant
        The scenario's plant (the simulated plant's model).
    reference : callable
        ``r(t)``, logged beside ``y``.
    timing : Timing
        The grid: ``t`` and the basic periods of a sensor period.
    steps : int
        Basic periods of the whole run (``timing.steps(duration)``); the last period's rows
        stop there.
    """

    def __init__(
        self,
        f: IO[str],
        plant: Plant,
        reference: Callable[[float], float],
        timing: Timing,
        steps: int,
    ) -> None:
        self.f = f
        self._sim = SimulatedPlant(plant)
        self._reference = reference
        self._timing = timing
        self._steps = steps
        self._e = 0  # next event to apply
        f.write(",".join(FINE_COLUMNS) + "\n")

    def period(self, k: int, events: Sequence[tuple[float, float]]) -> None:
        """Write the rows of sensor period ``k`` (every event up to its end is in ``events``)."""
        spp, sim, e = self._timing.steps_per_period, self._sim, self._e
        lines = []
        for t in np.arange(k * spp, min((k + 1) * spp, self._steps), dtype=np.float64):
            t = t * self._timing.t
            while e < len(events) and events[e][0] <= t:
                sim.write(events[e][1], events[e][0])
                e += 1
            y = sim.read(float(t))[0]
            r = float(self._reference(float(t)))
            lines.append(",".join(f"{v:.9g}" for v in (t, r, y, sim.u)) + "\n")
        self._e = e
        self.f.write("".join(lines))


class LocalJournal:
    """The log, trace, fine log and stats of a local run, written as it goes.

    The socket adapter calls :meth:`idle` while it waits for its next deadline; the journal
    writes there the log's and the trace's row of a period as soon as it closed, and its fine
    rows when the wait is long enough and no control packet is awaited, so that the longer
    writing does not delay a packet nor an actuation; at the latest once the next period
    closed too. Every ``sync_every`` s a helper thread fsyncs the CSVs and rewrites the stats
    (the stats are taken in the loop's thread).

    Parameters
    ----------
    log, trace : path
        The per-period log and the network trace (CSV, LF line endings).
    stats : path
        The stats JSON, rewritten atomically (:func:`~dualrate.outputs.write_atomic`).
    stats_of : callable
        Returns the stats of the run so far (``"complete"`` and ``"reason"`` are added).
    records : list of PeriodRecord
        The session's closed periods (:attr:`LocalSession.records
        <dualrate.runtime.local_session.LocalSession.records>`, read as it grows).
    events : list of (float, float)
        The plant's ``(now, u)`` writes (:attr:`SimulatedPlant.events
        <dualrate.runtime.plant_io.SimulatedPlant.events>`, read as it grows).
    fine : path or None
        The fine log; needs ``plant``, ``reference``, ``timing`` and ``steps`` (see
        :class:`FineLog`).
    sync_every : float
        Wall seconds between two fsyncs (and stats writes).
    margin : float
        Least wall seconds before the next deadline for the journal to write in the wait.
    clock : callable
        Wall clock, s (monotonic).
    cpu : callable
        The calling thread's CPU clock, s, which times the fine rows' writes: a write the
        scheduler preempted takes longer on the wall clock, not on this one.
    """

    def __init__(
        self,
        log: str | Path,
        trace: str | Path,
        stats: str | Path,
        stats_of: Callable[[], dict[str, Any]],
        records: Sequence[PeriodRecord],
        events: Sequence[tuple[float, float]] = (),
        *,
        fine: str | Path | None = None,
        plant: Plant | None = None,
        reference: Callable[[float], float] | None = None,
        timing: Timing | None = None,
        steps: int = 0,
        sync_every: float = 1.0,
        margin: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
        cpu: Callable[[], float] = time.thread_time,
    ) -> None:
        self.stats_path = stats
        self._stats_of = stats_of
        self._records, self._events = records, events
        self._sync_every, self._margin, self._clock, self._cpu = sync_every, margin, clock, cpu
        self._files: list[IO[str]] = []
        self._log = self._open(log, LOG_COLUMNS)
        self._trace = self._open(trace, TRACE_COLUMNS)
        self._fine: FineLog | None = None
        if fine is not None:
            if plant is None or reference is None or timing is None:
                raise ValueError("fine: needs plant, reference and timing")
            self._fine = FineLog(self._open(fine, None), plant, reference, timing, steps)
        self._rows_written = 0  # periods in the log and the trace
        self._fine_written = 0  # periods written whole (the fine log too)
        self._typical = 0.0  # CPU s a period's fine rows take (moving average)
        self._synced = clock()
        self._closed = False
        self.flush()
        self._syncer = Syncer(stats, self._files)
        # At once, before the first deadline: a local killed at any time leaves a stats file
        # that says it did not finish.
        self._syncer.submit(stats_text(stats_of(), complete=False, reason="running"))

    def _open(self, path: str | Path, header: Sequence[str] | None) -> IO[str]:
        f = open(path, "w", newline="", encoding="utf-8")
        self._files.append(f)
        if header is not None:
            f.write(",".join(header) + "\n")
        return f

    @property
    def pending(self) -> int:
        """Closed periods whose rows are not all written yet (the fine log's lag)."""
        return len(self._records) - self._fine_written

    def write_rows(self) -> None:
        """Write the log and trace rows of every closed period not written yet, and flush."""
        records = self._records
        if self._rows_written == len(records):
            return
        new = records[self._rows_written :]
        self._log.write("".join(log_row(r) for r in new))
        self._trace.write("".join(trace_row(r) for r in new))
        self._rows_written = len(records)
        self._log.flush()
        self._trace.flush()

    def write_next(self) -> None:
        """Write the rows of the next closed period (its fine rows with the log's and the
        trace's) and flush."""
        self.write_rows()
        if self._fine is not None:
            self._fine.period(self._records[self._fine_written].k, self._events)
            self._fine.f.flush()
        self._fine_written += 1

    def idle(self, rem: float, awaiting: bool) -> bool:
        """Work for a wait of ``rem`` wall s before the next deadline (``awaiting``: the
        current period's control packet has not come yet). Returns whether it did some.

        The log's and the trace's rows of a closed period are written at the first call (a
        few tens of microseconds). The fine rows (milliseconds a period) wait for a
        call without a packet awaited and with a wait of at least ``margin`` or 4 times
        their usual write time; once a second period has closed they no longer wait
        for the packet, and need a wait of their usual time and ``margin`` only (a write
        right before a deadline would make it late). Their usual time is CPU time: on the
        wall clock a write the scheduler preempted once would count as a long one, and
        under load the rows would then wait for a wait that never comes. The running stats
        need only ``margin`` (the file and its fsync are the helper thread's).
        """
        if rem <= 0:
            return False
        if self._rows_written < len(self._records):
            self.write_rows()
            return True
        roomy = rem >= max(self._margin, 4 * self._typical)
        # Two periods behind: no longer wait for a packet nor for 4 times the usual time,
        # only for the usual time and the margin before the next deadline, which the write
        # must not make late. (With 4 times, a period's rows that take over a quarter of the
        # longest wait, 5 ms of a 25 ms fast period, were never written again.)
        catch_up = rem >= self._margin + self._typical
        if (self.pending >= 2 and catch_up) or (self.pending == 1 and roomy and not awaiting):
            c0 = self._cpu()
            self.write_next()
            dt = self._cpu() - c0
            self._typical = dt if self._typical == 0 else 0.9 * self._typical + 0.1 * dt
            return True
        t0 = self._clock()
        if not awaiting and rem >= self._margin and t0 - self._synced >= self._sync_every:
            self._synced = t0
            self._syncer.submit(stats_text(self._stats_of(), complete=False, reason="running"))
            return True
        return False

    def flush(self) -> None:
        for f in self._files:
            f.flush()

    def close(self, *, complete: bool, reason: str) -> None:
        """Write what is left, fsync, close the files and write the final stats."""
        if self._closed:
            return
        self._closed = True
        try:
            while self.pending > 0:
                self.write_next()
            self.flush()
            self._syncer.close(stats_text(self._stats_of(), complete=complete, reason=reason))
        finally:
            for f in self._files:
                f.close()
