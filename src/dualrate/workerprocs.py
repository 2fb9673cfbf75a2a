"""How the local workers of :mod:`dualrate.parallel` are made, and the order they stop in.

The workers are forked by a ``forkserver`` (``spawn`` where there is none), never by the
calling process: it may run threads (a progress bar's, BLAS's), and a child forked from it
would inherit their locks in whatever state they were. :func:`context` starts the server
once:

- single-threaded, with one native thread per library (BLAS, OpenMP: :data:`THREAD_VARIABLES`
  set to 1 for it), and with the engine imported (``preload``), so that a worker starts in
  milliseconds with the engine imported;
- with SIGINT blocked, in the server and so in every worker it forks. A worker takes it
  only while it runs a task (:func:`task_interruptible`). A terminal's Ctrl-C goes to the
  whole process group; a server still importing, a worker still starting, or one waiting
  for its next task (outside the pool's ``try``) would die of it with a traceback. The
  calling process handles it and stops them; a task under way is stopped by it.

Each worker also limits the thread pools with threadpoolctl (:func:`worker_init`), so that
``W`` workers use ``W`` cores and not ``W`` times the BLAS threads.

At exit, concurrent.futures stops its pools from a hook that runs before ``atexit``'s; a
worker still being forked then finds the pool's semaphores gone and fails with a traceback.
:func:`before_executor_exit` runs a function of the caller's (waiting for its workers to
start) ahead of that hook.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Read by the native libraries when they load: one thread for those loaded later."""

_SERVER_STARTED = False
_HOOKED: set[Callable[[], None]] = set()  # the functions before_executor_exit registered
_LIMITS: Any = None
"""In a worker: its threadpoolctl limiter, kept alive for the worker's lifetime."""
_HOLDS_SIGINT = False
"""In a local worker: SIGINT is blocked but while a task runs (:func:`task_interruptible`)."""


def context(preload: tuple[str, ...]) -> multiprocessing.context.BaseContext:
    """The forkserver context, its server started (once) as the module says, ``preload``
    imported (with ``__main__`` and :mod:`dualrate.parallel`)."""
    global _SERVER_STARTED
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    if not _SERVER_STARTED:
        from multiprocessing import forkserver, resource_tracker

        # As the default, "__main__" too: a task function may live in the main script.
        ctx.set_forkserver_preload(["__main__", "dualrate.parallel", *preload])
        saved = {k: os.environ.get(k) for k in THREAD_VARIABLES}
        os.environ.update(dict.fromkeys(THREAD_VARIABLES, "1"))  # the server inherits them
        try:
            # The resource tracker first: starting it unblocks SIGINT on its thread.
            resource_tracker.ensure_running()
            _on_thread_without_sigint(forkserver.ensure_running)
        finally:
            for k, v in saved.items():
                if v is None:
                    del os.environ[k]
                else:
                    os.environ[k] = v
        _SERVER_STARTED = True
    return ctx


def _on_thread_without_sigint(fn: Callable[[], None]) -> None:
    """``fn()`` on a thread of its own that blocks SIGINT, so that the processes it starts
    inherit the block. Not on this thread: a Ctrl-C while it blocked SIGINT would wait for
    the unblock, and at times was lost (1 run in 12, interrupted 0.3-0.4 s in, ran to its end)."""
    errors: list[BaseException] = []

    def run() -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            fn()
        except BaseException as exc:  # raised again on the caller's thread
            errors.append(exc)

    t = threading.Thread(target=run, name="dualrate-fork-server", daemon=True)
    t.start()
    t.join()
    if errors:
        raise errors[0]


def worker_init() -> None:
    """A worker's initializer: one thread per native library, loaded or to be loaded; and
    SIGINT left blocked, taken while a task runs (:func:`task_interruptible`). A Ctrl-C that
    came while it started is dropped."""
    global _LIMITS, _HOLDS_SIGINT
    from threadpoolctl import threadpool_limits

    os.environ.update(dict.fromkeys(THREAD_VARIABLES, "1"))
    _LIMITS = threadpool_limits(limits=1)  # for the libraries already loaded
    if not hasattr(signal, "pthread_sigmask"):  # no signal masks (Windows): nothing blocked
        return
    if signal.SIGINT in signal.sigpending():
        signal.sigtimedwait({signal.SIGINT}, 0)
    _HOLDS_SIGINT = True


@contextlib.contextmanager
def task_interruptible() -> Iterator[None]:
    """In a local worker, SIGINT unblocked while the block runs (a task): a Ctrl-C from then
    stops the task, which the pool reports to the calling process (stopping the pool by
    then); one that came while the worker waited for the task stops it as it starts.
    Elsewhere (this process, a Dask worker) nothing changes."""
    if not _HOLDS_SIGINT:
        yield
        return
    try:  # a pending SIGINT is raised as soon as it is unblocked: it is blocked again
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


def before_executor_exit(fn: Callable[[], None]) -> None:
    """Run ``fn`` at this process's exit before concurrent.futures stops its pools (once per
    function; call it after concurrent.futures.process is imported, so that it runs first:
    those hooks run last registered first). Without the hook (a Python that has none), only
    ``atexit`` is left, and the function is not registered."""
    register = getattr(threading, "_register_atexit", None)
    if fn in _HOOKED or register is None:
        return
    try:
        register(fn)
    except RuntimeError:  # the interpreter is shutting down already
        return
    _HOOKED.add(fn)
