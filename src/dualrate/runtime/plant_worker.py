"""A runner of a driver's calls on a worker thread: a call that hangs cannot hold the loop.

:class:`WorkerThread` is the runner :class:`~dualrate.runtime.plant_guard.GuardedPlant` gives a
user's driver (``--plant-io python:MODULE:CLASS``): ``runner(fn, timeout)`` makes the call on a
thread of its own and waits at most ``timeout`` wall seconds for it.

>>> w = WorkerThread()
>>> w(lambda: 6 * 7, 1.0)
42
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from dualrate.runtime.plant_io import PlantIOError

R = TypeVar("R")


def _scheduling() -> tuple[int, int] | None:
    """The calling thread's scheduling policy and priority (Linux), or ``None``."""
    try:
        return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return None


class _Job:
    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn
        self.done = threading.Event()
        self.value: Any = None
        self.exc: BaseException | None = None
        self.sched = _scheduling()  # the loop's, for the worker to take

    def run(self) -> None:
        if self.sched is not None and self.sched != _scheduling():
            try:  # a worker below the loop's SCHED_FIFO would hold the GIL and be preempted
                os.sched_setscheduler(0, self.sched[0], os.sched_param(self.sched[1]))
            except OSError:
                pass
        try:
            self.value = self.fn()
        except BaseException as exc:  # handed back to the loop's thread
            self.exc = exc
        self.done.set()


class WorkerThread:
    """A runner that makes each call on a worker thread and waits at most ``timeout`` for it.

    The worker takes the calling thread's scheduling policy (``SCHED_FIFO`` with
    ``--rt-priority``), so that it is not preempted while it holds the interpreter's lock.
    A call that does not return in time raises ``PlantIOError("timeout", ...)`` and its
    thread is left behind (a daemon, it never holds the process up); the next call gets a
    new one. This is how a driver that hangs cannot hold the loop past the deadline.

    >>> w = WorkerThread()
    >>> w(lambda: 2 + 2, 1.0)
    4
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._jobs: list[_Job] = []
        self._thread: threading.Thread | None = None
        self._wake = threading.Condition(self._lock)

    def _serve(self) -> None:
        me = threading.current_thread()
        while True:
            with self._wake:
                while not self._jobs and self._thread is me:
                    self._wake.wait()
                if self._thread is not me:
                    return
                job = self._jobs.pop(0)
            job.run()

    def __call__(self, fn: Callable[[], R], timeout: float) -> R:
        job = _Job(fn)
        with self._wake:
            if self._thread is None:
                self._thread = threading.Thread(target=self._serve, name="plant-io", daemon=True)
                self._thread.start()
            self._jobs.append(job)
            self._wake.notify()
        if not job.done.wait(timeout):
            with self._wake:
                self._thread = None  # abandoned: it leaves when the call returns
                self._jobs.clear()
                self._wake.notify_all()
            raise PlantIOError("timeout", f"no answer in {timeout * 1e3:.1f} ms")
        if job.exc is not None:
            raise job.exc
        return job.value
