"""Faults at the plant side: a wrapper that keeps any :class:`~dualrate.runtime.plant_io.PlantIO`
from stopping the loop.

:class:`GuardedPlant` passes the loop's reads and writes to a driver, times each one, and
turns every way a call can go wrong into a counted *fault*: a
:class:`~dualrate.runtime.plant_io.PlantIOError` (its ``kind``), any other exception
(``error``), a call that took longer than the deadline (``timeout``) and a reading that is
not a finite number, or a state of the wrong size (``error``). It never raises. On a fault
it enters the fault state: it logs one line, stops using the device, and retries it with an
exponential backoff (``close()`` then ``open()``, when the driver has them), each attempt at
the first read or write past its instant; the first attempt that succeeds leaves the fault
state (one line). Meanwhile a read returns ``None`` (the period's measurement is not sent:
the remote's estimates stand in for it) and a write is not passed on. The fail-safe action
says what the device gets: ``hold`` writes nothing more (the device keeps the last action it
took), ``zero`` writes 0 first thing when the device is back.

The guard reads no clock of its own: the wall clock ``mono`` is injected, and a *runner*
makes each call (:func:`direct`, the call on the loop's thread, or
:class:`~dualrate.runtime.plant_worker.WorkerThread`, which gives up waiting for a driver that
hangs). The tests run it on a fake clock.

Examples
--------
>>> from dualrate.runtime.plant_io import PlantIOError
>>> class Flaky:
...     def __init__(self): self.fail = False
...     def read(self, now): return 0.25, (0.25, 0.0)
...     def write(self, u, now):
...         if self.fail: raise PlantIOError("disconnected", "link down")
>>> wall = [0.0]
>>> lines = []
>>> g = GuardedPlant(Flaky(), deadline=0.05, mono=lambda: wall[0], log=lines.append)
>>> g.read(0.0)
(0.25, (0.25, 0.0))
>>> g.plant.fail = True
>>> g.write(0.5, 0.1), g.read(0.1), g.in_fault
(False, None, True)
>>> g.plant.fail = False
>>> wall[0] = 0.1  # the first reconnection is due 0.1 s after the fault
>>> g.write(0.5, 0.2), g.in_fault, g.faults["disconnected"]
(True, False, 1)
>>> len(lines)
2
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from typing import Any, TypeVar

from dualrate.runtime.plant_io import PlantIO, PlantIOError
from dualrate.runtime.stats import percentiles_ms

R = TypeVar("R")

FAULT_KINDS = ("timeout", "status", "disconnected", "error")
"""The kinds a fault is counted by (those of :class:`PlantIOError`)."""


def direct(fn: Callable[[], R], timeout: float) -> R:
    """Run ``fn`` on the caller's thread (a call that returns late is still a timeout: the
    guard times every call itself).

    >>> direct(lambda: 3, 0.01)
    3
    """
    return fn()


def fault_kind(exc: BaseException) -> str:
    """The kind a failed call counts as.

    >>> fault_kind(PlantIOError("status", "BadNodeIdUnknown")), fault_kind(TimeoutError())
    ('status', 'timeout')
    >>> fault_kind(ConnectionResetError()), fault_kind(KeyError("x"))
    ('disconnected', 'error')
    """
    if isinstance(exc, PlantIOError):
        return exc.kind if exc.kind in FAULT_KINDS else "error"
    if isinstance(exc, TimeoutError):
        return "timeout"
    if isinstance(exc, ConnectionError | EOFError):
        return "disconnected"
    return "error"


def backoff_schedule(first: float, cap: float, n: int) -> list[float]:
    """The waits before the first ``n`` reconnection attempts: ``first``, doubling to ``cap``.

    >>> backoff_schedule(0.1, 2.0, 7)
    [0.1, 0.2, 0.4, 0.8, 1.6, 2.0, 2.0]
    """
    return [min(cap, first * 2.0**i) for i in range(n)]


class GuardedPlant:
    """A plant driver behind a deadline, a fail-safe action and reconnection with backoff.

    Parameters
    ----------
    plant : PlantIO
        The driver (it may have ``open()`` and ``close()``).
    deadline : float
        Wall seconds a read or a write may take (a longer one is a fault), and a
        reconnection attempt (``close()``, ``open()`` and the fail-safe write) as a whole: a
        call that triggers an attempt holds the loop at most twice the deadline.
    fail_safe : {"hold", "zero"}
        ``hold``: the device keeps the last action it took; ``zero``: 0 is written first
        when the device is back.
    mono : callable
        The wall clock, s (``time.monotonic``).
    log : callable or None
        Receives one line when the fault state is entered and one when it is left.
    runner : callable
        ``runner(fn, timeout)`` makes a call: :func:`direct` or a
        :class:`~dualrate.runtime.plant_worker.WorkerThread`.
    backoff : (float, float)
        Wall seconds from a fault to the first reconnection attempt, doubling after each
        failed attempt up to the second value.
    n_state : int or None
        The size of the state a reading must carry (``None``: any).

    Attributes
    ----------
    faults : Counter
        Faults by kind (one per entry into the fault state).
    changes : list of dict
        ``{"t", "change": "enter" | "leave", "kind"}`` of every change of the fault state
        (``t`` in scenario seconds).
    read_s, write_s : list of float
        Wall seconds of every read and write passed to the device.
    attempts : int
        Reconnection attempts made.
    missing : int
        Reads that gave no reading (a fault, or the fault state).
    """

    def __init__(
        self,
        plant: PlantIO,
        *,
        deadline: float,
        fail_safe: str = "hold",
        mono: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] | None = None,
        runner: Callable[[Callable[[], Any], float], Any] = direct,
        backoff: tuple[float, float] = (0.1, 2.0),
        n_state: int | None = None,
    ) -> None:
        if not deadline > 0:
            raise ValueError("timeout: must be positive")
        if fail_safe not in ("hold", "zero"):
            raise ValueError("fail_safe: must be 'hold' or 'zero'")
        self.plant = plant
        self.deadline = deadline
        self.fail_safe = fail_safe
        self.mono = mono
        self._log = log
        self.runner = runner
        self.backoff = backoff
        self.n_state = n_state
        self.in_fault = False
        self.faults: Counter[str] = Counter({k: 0 for k in FAULT_KINDS})
        self.changes: list[dict[str, Any]] = []
        self.read_s: list[float] = []
        self.write_s: list[float] = []
        self.attempts = 0
        self.missing = 0
        self.u_written: float | None = None
        self._events: list[tuple[float, float]] = []
        self._wait = backoff[0]
        self._retry_at = math.inf
        self._tries = 0  # reconnection attempts of the current fault

    @property
    def events(self) -> list[tuple[float, float]]:
        """``(now, u)`` of every write that reached the device in time, in order (the
        fail-safe 0 included): the simulated plant's own record, whatever the driver."""
        return self._events

    def _call(
        self, fn: Callable[[], R], times: list[float] | None, what: str, limit: float = 0.0
    ) -> R:
        """``fn()`` through the runner; a fault when it takes longer than ``limit`` (default:
        the deadline)."""
        limit = limit or self.deadline
        t0 = self.mono()
        try:
            return_value = self.runner(fn, limit)
        finally:
            took = self.mono() - t0
            if times is not None:
                times.append(took)
        if took > limit:
            raise PlantIOError("timeout", f"{what} took {took * 1e3:.1f} ms > {limit * 1e3:.1f} ms")
        return return_value

    def rest_reading(self, limit: float) -> tuple[float, tuple[float, ...]]:
        """The reading before the run (at scenario time 0), within ``limit`` wall seconds:
        a failure raises (it is not a fault of the loop, which has not begun)."""
        return self._checked(self._call(lambda: self.plant.read(0.0), self.read_s, "read", limit))

    def _checked(self, reading: Any) -> tuple[float, tuple[float, ...]]:
        """``(y, x)`` as floats; a bad reading is an ``error``."""
        y, x = reading
        out = (float(y), tuple(float(v) for v in x))
        if not all(math.isfinite(v) for v in (out[0], *out[1])):
            raise PlantIOError("error", f"bad reading y={y!r} x={x!r}: not finite")
        if self.n_state is not None and len(out[1]) not in (0, self.n_state):
            raise PlantIOError("error", f"bad reading: state of {len(out[1])} values")
        return out

    def read(self, now: float) -> tuple[float, tuple[float, ...]] | None:
        """Output and state at ``now`` (scenario s), or ``None`` on a fault or in the fault
        state."""
        if not self._ready(now):
            self.missing += 1
            return None
        try:
            reading = self._checked(self._call(lambda: self.plant.read(now), self.read_s, "read"))
        except Exception as exc:
            self._enter(exc, now, "read")
            self.missing += 1
            return None
        return reading

    def write(self, u: float, now: float) -> bool:
        """Command ``u`` from ``now`` on; ``False`` when it did not reach the device."""
        if not self._ready(now):
            return False
        try:
            self._call(lambda: self.plant.write(u, now), self.write_s, "write")
        except Exception as exc:
            self._enter(exc, now, "write")
            return False
        self.u_written = u
        self._events.append((now, float(u)))
        return True

    def _enter(self, exc: Exception, now: float, what: str) -> None:
        kind = fault_kind(exc)
        self.faults[kind] += 1
        self.in_fault = True
        self._wait = self.backoff[0]
        self._retry_at = self.mono() + self._wait
        self._tries = 0
        self.changes.append({"t": round(now, 6), "change": "enter", "kind": kind})
        if self._log is not None:
            why = str(exc) if isinstance(exc, PlantIOError) else f"{type(exc).__name__}: {exc}"
            self._log(
                f"dualrate local: t={now:.3f}: plant fault at {what} ({why}); "
                f"fail-safe '{self.fail_safe}', reconnecting"
            )

    def _ready(self, now: float) -> bool:
        """Whether the device may be used now: no fault, or a reconnection that succeeds."""
        if not self.in_fault:
            return True
        if self.mono() < self._retry_at:
            return False
        self.attempts += 1
        self._tries += 1
        t0 = self.mono()

        def left() -> float:  # the attempt as a whole takes at most the deadline
            rem = self.deadline - (self.mono() - t0)
            if rem <= 0:
                raise PlantIOError("timeout", "reconnection took the whole deadline")
            return rem

        try:
            close = getattr(self.plant, "close", None)
            if close is not None:
                try:
                    self._call(close, None, "close", left())
                except Exception:
                    pass  # the link is gone already
            open_ = getattr(self.plant, "open", None)
            if open_ is not None:
                self._call(open_, None, "open", left())
            if self.fail_safe == "zero":
                self._call(lambda: self.plant.write(0.0, now), self.write_s, "write", left())
                self.u_written = 0.0
                self._events.append((now, 0.0))
        except Exception:
            self._wait = min(self.backoff[1], 2.0 * self._wait)
            self._retry_at = self.mono() + self._wait
            return False
        self.in_fault = False
        self._retry_at = math.inf
        self.changes.append({"t": round(now, 6), "change": "leave", "kind": ""})
        if self._log is not None:
            self._log(
                f"dualrate local: t={now:.3f}: plant back (reconnected at attempt {self._tries})"
                + ("; wrote the fail-safe 0" if self.fail_safe == "zero" else "")
            )
        return True

    def close(self) -> None:
        """Close the driver if it has ``close()`` (at the end of a run; errors ignored)."""
        close = getattr(self.plant, "close", None)
        if close is not None:
            try:
                self._call(close, None, "close")
            except Exception:
                pass

    def stats(self) -> dict[str, Any]:
        """The guard's part of the local's ``--stats``: I/O times and faults."""
        return {
            "io": {
                "read_ms": percentiles_ms(self.read_s),
                "write_ms": percentiles_ms(self.write_s),
            },
            "plant_faults": dict(self.faults),
            "plant_fault_changes": list(self.changes),
            "plant_reconnect_attempts": self.attempts,
            "measurements_missing": self.missing,
            "fail_safe": self.fail_safe,
        }
