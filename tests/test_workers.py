"""Workers: the pool of :mod:`dualrate.parallel`, and montecarlo's numbers whatever the workers."""

from __future__ import annotations

import contextlib
import importlib
import json
import operator
import os
from pathlib import Path

import pytest
from threadpoolctl import threadpool_info

import rt
from dualrate.cli import main
from dualrate.parallel import run_tasks

SMALL = ["montecarlo", "--runs", "7", "--duration", "2", "--seed", "5", "--chunk", "3"]
"""Three chunks (3 + 3 + 1 runs), so that two workers share the work."""


def montecarlo_json(tmp_path: Path, *argv: str) -> dict[str, object]:
    out = tmp_path / "_".join(argv).replace("-", "")
    assert main([*SMALL, *argv, "--out", str(out)]) == 0
    doc = json.loads((out / "montecarlo.json").read_text())
    meta = doc.pop("meta")
    assert meta["basic_steps"] > 0
    return doc


def test_montecarlo_statistics_do_not_depend_on_workers(tmp_path: Path) -> None:
    one = montecarlo_json(tmp_path, "--workers", "1")
    two = montecarlo_json(tmp_path, "--workers", "2")
    assert one == two
    assert one["runs"] == 7


def test_montecarlo_on_dask_gives_the_same_statistics(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    one = montecarlo_json(tmp_path, "--workers", "1")
    dask = montecarlo_json(tmp_path, "--workers", "2", "--dask", "local")
    assert one == dask


@pytest.mark.parametrize("workers", ["0", "-2"])
def test_montecarlo_rejects_workers(
    tmp_path: Path, workers: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*SMALL, "--workers", workers, "--out", str(tmp_path)]) == 2
    assert "--workers: workers:" in capsys.readouterr().err


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_results_come_back_in_task_order(workers: int) -> None:
    tasks = [(i, 10 * i) for i in range(5)]
    assert run_tasks(operator.add, tasks, workers=workers) == [11 * i for i in range(5)]


def test_done_is_called_once_per_task() -> None:
    seen: list[int] = []
    run_tasks(operator.neg, [(1,), (2,), (3,)], workers=2, done=seen.append)
    assert sorted(seen) == [0, 1, 2]


def test_workers_run_numpy_on_one_thread() -> None:
    """A worker that imports numpy after it starts still gets one BLAS thread."""
    infos = run_tasks(
        threadpool_info,
        [(), ()],
        workers=2,
        initializer=importlib.import_module,
        initargs=("numpy",),
    )
    for info in infos:
        blas = [lib for lib in info if lib["user_api"] == "blas"]
        assert blas
        assert all(lib["num_threads"] == 1 for lib in blas)


def test_rejects_zero_workers() -> None:
    with pytest.raises(ValueError, match="^workers:"):
        run_tasks(operator.neg, [(1,)], workers=0)


def test_a_call_on_a_thread_and_one_here_share_the_pool() -> None:
    """reproduce's studies run on a thread while this thread runs its own call: both get
    their results in order, and the smaller call takes the running pool as it is."""
    import time

    from dualrate import parallel

    parallel.start_workers(3)
    pool = parallel._pool(3)
    bg = parallel.in_background(run_tasks, time.sleep, [(0.05,)] * 6 + [(0.0,)], workers=3)
    here = run_tasks(operator.add, [(i, 1) for i in range(4)], workers=2)
    assert here == [1, 2, 3, 4]
    assert bg.wait() == [None] * 7
    assert parallel._pool(2) is pool  # not replaced by one of 2


def test_in_background_raises_what_the_call_raised() -> None:
    from dualrate.parallel import in_background

    bg = in_background(run_tasks, operator.truediv, [(1, 0)], workers=1)
    with pytest.raises(ZeroDivisionError):
        bg.wait()


def test_the_pool_is_not_replaced_while_a_thread_uses_it() -> None:
    """A call that needs more processes than the running pool has, while another thread's
    call runs on it, is refused (replacing the pool would cancel that call's tasks)."""
    import time

    from dualrate import parallel

    parallel.start_workers(2)
    n = parallel._POOL_SIZE + 1
    bg = parallel.in_background(run_tasks, time.sleep, [(1.0,), (1.0,)], workers=2)
    deadline = time.monotonic() + 30
    while not parallel._ACTIVE and time.monotonic() < deadline:  # its call has the pool
        time.sleep(0.01)
    with pytest.raises(RuntimeError, match="^workers: the pool is in use"):
        run_tasks(operator.neg, [(1,)] * n, workers=n)
    assert bg.wait() == [None, None]
    assert run_tasks(operator.neg, [(1,)] * n, workers=n) == [-1] * n  # free again: replaced


@rt.realtime
def test_an_interrupted_wait_exits_at_once() -> None:
    """Ctrl-C while reproduce waits for its studies: the process exits at once, the tasks
    not started cancelled (else the exit waits for every one: 40 tasks of 2 s on two
    workers, 40 s)."""
    import signal
    import subprocess
    import sys

    code = (
        "import sys, threading, time\n"
        "from dualrate import parallel\n"
        "parallel.start_workers(2)\n"
        "bg = parallel.in_background(parallel.run_tasks, time.sleep, [(2.0,)] * 40, workers=2)\n"
        "while not parallel._ACTIVE:  # its tasks are submitted\n"
        "    time.sleep(0.01)\n"
        "try:  # told from a timer, so that the signal comes inside wait()\n"
        "    threading.Timer(0.2, lambda: print('waiting', flush=True)).start()\n"
        "    bg.wait()\n"
        "except KeyboardInterrupt:\n"
        "    sys.exit(130)\n"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=rt.default_sigint,
        start_new_session=True,  # its fork server and workers too, for the kill below
    )
    try:
        assert p.stdout is not None and p.stdout.readline() == "waiting\n"
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=20) == 130
    finally:
        with contextlib.suppress(ProcessLookupError):  # a failed run leaves none behind
            os.killpg(p.pid, signal.SIGKILL)
        p.wait()


def test_an_interrupted_wait_leaves_the_pool_to_the_next_call() -> None:
    import signal
    import time
    from concurrent.futures import CancelledError

    from dualrate import parallel

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    parallel.start_workers(2)
    # 40 tasks: those already handed to the workers (up to about twice their number) run
    # on, the others are cancelled
    bg = parallel.in_background(run_tasks, time.sleep, [(0.5,)] * 40, workers=2)
    deadline = time.monotonic() + 30
    while not parallel._ACTIVE and time.monotonic() < deadline:  # its tasks are submitted
        time.sleep(0.01)
    old = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(KeyboardInterrupt):
            bg.wait()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    with pytest.raises(CancelledError):  # its tasks not started were cancelled: it ended
        bg.wait()
    assert run_tasks(operator.neg, [(1,), (2,)], workers=2) == [-1, -2]


def test_a_call_given_up_on_runs_none_of_its_queued_tasks(tmp_path: Path) -> None:
    """The pool hands its workers one task more than it has workers: cancelling the call's
    futures cannot stop that one, so it would run to its end (a Ctrl-C'd ``montecarlo`` then
    waited for a whole chunk). Given up on, it returns at once: only the running tasks ever
    start, the queued one does not."""
    import subprocess
    from concurrent.futures import CancelledError

    from dualrate import parallel

    release = tmp_path / "release"
    script = f"mktemp -p {tmp_path} started.XXXX; until [ -e {release} ]; do sleep 0.01; done"
    started = lambda: len(list(tmp_path.glob("started.*")))  # noqa: E731
    parallel.start_workers(2)
    n = parallel._POOL_SIZE  # 2, or more if an earlier test started more
    tasks = [(["sh", "-c", script],)] * (n + 6)
    bg = parallel.in_background(run_tasks, subprocess.run, tasks, workers=n)
    rt.wait_for(lambda: started() == n, 60)  # every worker busy, one more task queued
    bg.cancel()
    release.touch()
    with pytest.raises((CancelledError, RuntimeError)):
        bg.wait()
    pool = parallel._POOL
    assert pool is not None
    rt.wait_for(lambda: not pool._pending_work_items, 60)  # every handed task came back
    assert started() == n
    assert run_tasks(operator.neg, [(1,), (2,)], workers=2) == [-1, -2]  # the pool goes on


def _signals(pid: int, field: str) -> int:
    """A signal mask of ``/proc/PID/status`` (``SigBlk``, ``ShdPnd``, ...), 0 if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1], 16)
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0


@rt.realtime
def test_a_worker_waiting_for_a_task_is_not_ended_by_a_ctrl_c() -> None:
    """A terminal's Ctrl-C reaches the workers too. One waiting for its next task holds
    SIGINT blocked (it would die of it there with a traceback, outside the pool's ``try``):
    the signal stays pending, and the worker ends cleanly when the pool stops."""
    import signal

    from dualrate import parallel

    parallel._shutdown()  # a pool of this test's own
    assert run_tasks(operator.neg, [(1,), (2,)], workers=2) == [-1, -2]
    pool = parallel._POOL
    assert pool is not None
    procs = dict(pool._processes)
    bit = 1 << (signal.SIGINT - 1)
    for pid in procs:
        rt.wait_for(lambda pid=pid: _signals(pid, "SigBlk") & bit, 30)  # waiting, blocked
        os.kill(pid, signal.SIGINT)
    for pid in procs:
        rt.wait_for(lambda pid=pid: _signals(pid, "ShdPnd") & bit, 30)  # pending, alive
    parallel._shutdown()
    assert [p.exitcode for p in procs.values()] == [0] * len(procs)


def _maps(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/maps").read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return b""


@rt.realtime
@pytest.mark.parametrize("after", ["server", "workers"])
def test_ctrl_c_while_the_workers_start_is_one_line(tmp_path: Path, after: str) -> None:
    """A terminal's Ctrl-C (SIGINT to the whole process group) while the fork server
    imports the engine, or once the workers are forked, ends ``montecarlo --workers 2``
    with exit 130 and its one line: no traceback from the server, a worker or the
    executor's exit, and no process left. The signal is sent when the processes are seen
    (``/proc``), not after a time. (A worker waiting for a task: the test above.)"""
    import signal
    import subprocess
    import sys
    import time

    command = "montecarlo"
    argv = [sys.executable, "-m", "dualrate.cli", "montecarlo", "--runs", "20000",
            "--workers", "2", "--out", str(tmp_path / "mc")]  # fmt: skip
    # SIGINT at its default: pytest's process may have it ignored (started as a background
    # job of a shell), and a child inherits that; montecarlo then never saw the Ctrl-C
    p = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                         start_new_session=True, preexec_fn=rt.default_sigint)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and p.poll() is None:
            kids = rt.children_of(p.pid)
            server = [c for c in kids if b"forkserver" in Path(f"/proc/{c}/cmdline").read_bytes()]
            # The server is importing once it has numpy (the engine takes longer after it).
            if after == "server" and server and b"numpy" in _maps(server[0]):
                break
            if after == "workers" and server and len(rt.children_of(server[0])) >= 2:
                break
            time.sleep(0.002)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
        left = True  # the server and the workers end with it (the group empties)
        deadline = time.monotonic() + 30
        while left and time.monotonic() < deadline:
            try:
                os.killpg(p.pid, 0)
                time.sleep(0.05)
            except ProcessLookupError:
                left = False
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    # Its own lines only (the ETA, which a worker may print after the Ctrl-C, and the stop):
    lines = err.strip().splitlines()
    assert lines.count(f"dualrate {command}: interrupted") == 1, err
    assert all(ln.startswith(f"dualrate {command}: ") for ln in lines), err
    assert "Traceback" not in err, err
    assert not left
