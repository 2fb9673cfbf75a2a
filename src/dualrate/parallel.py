"""One way to run independent tasks on every core: local processes or Dask distributed.

``montecarlo``, ``sweep`` and ``reproduce`` all hand :func:`run_tasks` a module-level
function and a list of argument tuples and get the results back in the order of the
tasks, whatever the number of workers and whichever finishes first. So a result never
depends on how many workers ran it, only on how the work was cut into tasks, which is
the caller's business.

Local workers are forked by a ``forkserver``, never by this process, with the engine
imported and one thread per native library (:mod:`dualrate.workerprocs`: how, and why).
One worker, or one task, runs in this process under the same limit of threads.

The local pool outlives a call: the next :func:`run_tasks` reuses its workers, and
:func:`start_workers` starts them ahead, on a thread of this process, while this process
does its own preparation (the fork server imports the engine meanwhile, on another core).

Examples
--------
>>> import operator
>>> run_tasks(operator.add, [(1, 2), (3, 4)], workers=1)
[3, 7]
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import os
import pickle
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from dualrate import workerprocs

if TYPE_CHECKING:
    from concurrent.futures import Future, ProcessPoolExecutor

R = TypeVar("R")

_POOL: ProcessPoolExecutor | None = None
_POOL_SIZE = 0
_CALLS = itertools.count()
_WORKER_CPU = 0.0
_STARTING: threading.Event | None = None
"""Set when the thread of :func:`start_workers` has started the workers (``None``: none)."""
_START_ERROR: list[BaseException] = []
"""What that thread raised, raised again by the next call that waits for it."""
_PRELOADS: list[Future[None]] = []
"""The futures :func:`start_workers` submitted to start the workers (one each)."""
_POOL_LOCK = threading.RLock()
"""Held while the pool is made or replaced, and while the call counters change."""
_ACTIVE = 0
"""Calls of :func:`run_tasks` on the local pool under way (on any thread)."""
_THREAD = threading.local()
"""``background``: on a thread of :func:`in_background`, its :class:`Background`."""

_ABANDONED: Any = None
"""The calls given up on (a ring of call numbers, shared with the pool's workers): a task of
one that a worker takes, queued before its call stopped, returns at once."""
_RING = 64

# In a worker:
_INITIALISED: Any = None
"""The call whose initializer this worker ran last."""


def default_workers() -> int:
    """Worker processes by default: one per core (``os.cpu_count()``)."""
    return os.cpu_count() or 1


def worker_cpu_s() -> float:
    """CPU seconds spent so far in tasks run by workers (local processes or Dask)."""
    return _WORKER_CPU


def start_workers(workers: int, preload: Sequence[str] = ()) -> None:
    """Start ``workers`` local processes, with the ``preload`` modules imported, and return
    at once.

    The modules are imported by the fork server if this call starts it, else by each
    worker. The fork server is started here; the workers are forked on a thread, which
    waits for the server's imports, so that this process goes on meanwhile. A later
    :func:`run_tasks` with as many workers waits for that thread and finds them ready.
    """
    global _STARTING
    _join_start()
    old = _POOL
    pool = _pool(workers, tuple(preload))
    if pool is old:  # running already
        return

    started = threading.Event()

    def fork() -> None:
        try:
            # Every worker now: a submit forks one only when no worker is idle, and the
            # first worker may be idle again before the next submit (a new pool has not
            # started its manager thread, which _launch_processes requires).
            launch = getattr(pool, "_launch_processes", None)
            if launch is not None:
                launch()
            _PRELOADS[:] = [pool.submit(_preload, tuple(preload)) for _ in range(workers)]
        except BaseException as exc:  # raised again by _join_start, on the caller's thread
            _START_ERROR.append(exc)
        finally:
            started.set()

    threading.Thread(target=fork, name="dualrate-start-workers", daemon=True).start()
    _STARTING = started


def _join_start() -> None:
    """Wait for the workers :func:`start_workers` is forking (on an event, not with
    ``Thread.join``: in Python 3.11 a join interrupted by Ctrl-C marks the thread ended
    while it still runs, and the next join returns at once)."""
    global _STARTING
    if _STARTING is not None:
        _STARTING.wait()
        _STARTING = None
    if _START_ERROR:
        raise _START_ERROR.pop()


def _preload(modules: tuple[str, ...]) -> None:
    import importlib

    for name in modules:
        importlib.import_module(name)


def _task(
    call: Any,
    initializer: Callable[..., None] | None,
    initargs: bytes,
    fn: Callable[..., R],
    args: tuple[Any, ...],
) -> tuple[R, float]:
    """One task in a worker: the call's initializer first if this worker has not run it
    (``initargs``: its arguments, pickled)."""
    global _INITIALISED
    if _ABANDONED is not None and _ABANDONED[call[1] % _RING] == call[1]:
        raise RuntimeError("workers: the call was given up on")
    with workerprocs.task_interruptible():
        c0 = time.process_time()
        if initializer is not None and _INITIALISED != call:
            initializer(*pickle.loads(initargs))
            _INITIALISED = call
        return fn(*args), time.process_time() - c0


def _pool(workers: int, preload: tuple[str, ...] = ()) -> ProcessPoolExecutor:
    """The local pool, with at least ``workers`` processes: the running one if it has as
    many (a call with fewer tasks than its processes leaves some idle; the results do not
    depend on it), else a new one of ``workers``. The running pool is replaced only while
    no call of :func:`run_tasks` on it is under way (one may run on another thread,
    :func:`in_background`)."""
    global _POOL, _POOL_SIZE, _ABANDONED
    with _POOL_LOCK:
        if _POOL is not None and _POOL_SIZE < workers:
            if _ACTIVE:
                raise RuntimeError("workers: the pool is in use by a call on another thread")
            _shutdown()
        if _POOL is None:
            from concurrent.futures import ProcessPoolExecutor

            workerprocs.before_executor_exit(_finish_start)
            context = workerprocs.context(preload)
            # Now that multiprocessing.util is imported: _shutdown before its exit hook,
            # which joins every worker left (hooks run last registered first).
            atexit.unregister(_shutdown)
            atexit.register(_shutdown)
            _ABANDONED = context.RawArray("q", [-1] * _RING)
            _POOL = ProcessPoolExecutor(
                workers, mp_context=context, initializer=_worker_init, initargs=(_ABANDONED,)
            )
            _POOL_SIZE = workers
        return _POOL


def _worker_init(abandoned: Any) -> None:
    global _ABANDONED
    _ABANDONED = abandoned
    workerprocs.worker_init()


def _abandon(futures: dict[Future[Any], int], call: int) -> None:
    """Give up on ``call``: cancel its tasks not handed to a worker yet, and mark it, so that
    those handed already (the pool queues one more than it has workers) are not run."""
    if _ABANDONED is not None and not all(fut.done() for fut in futures):
        _ABANDONED[call % _RING] = call
    for fut in futures:
        fut.cancel()


def _finish_start() -> None:
    """At exit: let the workers being forked start (their preload futures done), quietly:
    a failure to start, as the process ends, is nothing to tell."""
    from concurrent.futures import wait

    _START_ERROR.clear()
    with contextlib.suppress(BaseException):
        _join_start()
        wait(_PRELOADS, timeout=30.0)
    _PRELOADS.clear()


@atexit.register
def _shutdown() -> None:
    """Stop the pool, and any of its workers its own thread left running: a Ctrl-C just
    after they were forked left one at times (1 run in 20-35, loaded), which
    multiprocessing's exit hook then joined for ever."""
    global _POOL
    _join_start()
    if _POOL is not None:
        workers = list((_POOL._processes or {}).values())
        _POOL.shutdown(wait=True, cancel_futures=True)
        _POOL = None
        for p in workers:
            if p.is_alive():
                p.terminate()
                p.join(5.0)


def run_tasks(
    fn: Callable[..., R],
    tasks: Sequence[tuple[Any, ...]],
    *,
    workers: int | None = None,
    dask: str | None = None,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
    done: Callable[[int], None] | None = None,
) -> list[R]:
    """``[fn(*task) for task in tasks]``, on ``workers`` processes or on Dask.

    Parameters
    ----------
    fn : callable
        A module-level function (workers import it by name).
    tasks : sequence of tuple
        Positional arguments of each call; each tuple is pickled to its worker.
    workers : int or None
        Local processes (``None``: :func:`default_workers`), at most one per task; with one,
        the tasks run in this process. With ``dask``, the workers of a ``"local"`` cluster.
    dask : str or None
        A Dask scheduler address, or ``"local"`` for a ``LocalCluster`` of ``workers``
        single-threaded processes; ``None`` for local processes.
    initializer, initargs
        Called as ``initializer(*initargs)`` in each worker (or in this process) before the
        first task of this call it runs.
    done : callable or None
        Called in this process with the task's index as each task finishes.

    Returns
    -------
    list
        The results, in the order of ``tasks``.
    """
    global _WORKER_CPU
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError("workers: must be at least 1")
    workers = min(workers, max(1, len(tasks)))
    out: list[Any] = [None] * len(tasks)
    if dask is None and workers == 1:
        for i, result in _here(fn, tasks, initializer, initargs):
            out[i] = result
            if done is not None:
                done(i)
        return out
    call = (os.getpid(), next(_CALLS))
    # The initializer's arguments pickled once for the call, not once per task: a worker
    # unpickles them with its first task of the call only.
    packed = pickle.dumps(initargs, protocol=pickle.HIGHEST_PROTOCOL)
    wrapped = [(call, initializer, packed, fn, task) for task in tasks]
    if dask is None:
        finished = _on_processes(wrapped, workers, call[1])
    else:
        from dualrate.dask_tasks import on_dask

        finished = on_dask(_task, wrapped, dask, workers)
    for i, (result, cpu) in finished:
        out[i] = result
        with _POOL_LOCK:  # another thread's call may add its own
            _WORKER_CPU += cpu
        if done is not None:
            done(i)
    return out


class Background(Generic[R]):
    """A call running on a daemon thread (:func:`in_background`): :meth:`wait` for its
    result, or :meth:`cancel` it."""

    def __init__(self, fn: Callable[..., R], args: tuple[Any, ...], kwargs: dict[str, Any]):
        self._box: list[R] = []
        self._err: list[BaseException] = []
        self.cancelled = False  # its thread gets no pool again
        self.calls: list[tuple[dict[Any, int], int]] = []  # its calls' futures and numbers
        # An Event, not Thread.join: an interrupted join marks the thread stopped while it
        # runs (Python 3.11), and a second join returns at once.
        self._done = threading.Event()

        def target() -> None:
            _THREAD.background = self
            try:
                self._box.append(fn(*args, **kwargs))
            except BaseException as exc:  # raised again on the caller's thread by wait()
                self._err.append(exc)
            finally:
                self._done.set()

        threading.Thread(target=target, name=f"dualrate-{fn.__name__}", daemon=True).start()

    def wait(self) -> R:
        """The call's result, or what it raised; interrupted (Ctrl-C), :meth:`cancel`."""
        try:
            self._done.wait()
        except BaseException:
            self.cancel()
            raise
        if self._err:
            raise self._err[0]
        return self._box[0]

    def cancel(self) -> None:
        """Give up on its tasks not started yet, or the exit would wait for every one of
        them (the running ones finish; the pool stays for other calls); its call then
        raises, and the thread gets no pool again."""
        with _POOL_LOCK:
            self.cancelled = True
            for futures, call in self.calls:
                _abandon(futures, call)


def in_background(fn: Callable[..., R], *args: Any, **kwargs: Any) -> Background[R]:
    """Start ``fn(*args, **kwargs)`` on a daemon thread and return at once.

    For a caller whose ``fn`` hands its tasks to the local pool (:func:`run_tasks` with
    more than one worker) while it goes on with its own work in this process: the workers
    run the tasks in the order they were submitted, the background call's first. Its tasks
    must not run in this process (one worker), where they would share its state. The
    thread is a daemon, so that an interrupted caller does not wait for it at exit; a
    caller that fails before it waits should :meth:`~Background.cancel` it.
    """
    return Background(fn, args, kwargs)


def _here(
    fn: Callable[..., R],
    tasks: Sequence[tuple[Any, ...]],
    initializer: Callable[..., None] | None,
    initargs: tuple[Any, ...],
) -> Iterator[tuple[int, R]]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        if initializer is not None:
            initializer(*initargs)
        for i, task in enumerate(tasks):
            yield i, fn(*task)


def _on_processes(
    wrapped: list[tuple[Any, ...]], workers: int, call: int
) -> Iterator[tuple[int, tuple[Any, float]]]:
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    global _ACTIVE
    futures: dict[Future[tuple[Any, float]], int] = {}
    background: Background[Any] | None = getattr(_THREAD, "background", None)
    active = False
    _join_start()
    try:
        # One hold of the lock, so that Background.cancel sees all the futures or none.
        with _POOL_LOCK:
            if background is not None and background.cancelled:
                raise RuntimeError("workers: the call was interrupted")
            pool = _pool(workers)
            _ACTIVE, active = _ACTIVE + 1, True
            futures = {pool.submit(_task, *w): i for i, w in enumerate(wrapped)}
            if background is not None:
                background.calls.append((futures, call))
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    except BrokenProcessPool:
        _shutdown()
        raise
    finally:
        if active:
            with _POOL_LOCK:
                _ACTIVE -= 1
        _abandon(futures, call)  # after an error: the tasks not run yet
