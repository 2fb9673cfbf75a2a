"""Stats and logs kept on disk while a process runs: fsyncs and atomic rewrites off its loop.

:class:`Syncer` is a helper thread that fsyncs files and rewrites a JSON file atomically
(:func:`~dualrate.outputs.write_atomic`), so that a loop never waits for the disk;
:class:`PeriodicStats` rewrites the stats of ``remote`` and ``relay`` every second with
``"complete": false, "reason": "running"`` (:func:`stats_text`), and at exit with how they
ended. The local's outputs use a :class:`Syncer` too
(:class:`~dualrate.runtime.journal.LocalJournal`).
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

from dualrate.outputs import write_atomic


class Syncer:
    """A helper thread that fsyncs files and rewrites a JSON file atomically, off the loop
    (``path`` ``None``: it only fsyncs).

    :meth:`submit` hands it the new text (dropped if the last one is still being written);
    an ``OSError`` of the thread is raised by the next :meth:`submit` or by :meth:`close`.

    >>> import os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "s.json")
    >>> s = Syncer(path, [])
    >>> s.submit("{}\\n"); s.close()
    >>> open(path).read()
    '{}\\n'
    """

    def __init__(self, path: str | Path | None, files: Sequence[IO[str]]) -> None:
        self.path, self.files = path, files
        self._jobs: queue.Queue[str | None] = queue.Queue(maxsize=1)
        self._error: OSError | None = None
        self._thread = threading.Thread(target=self._loop, name="syncer", daemon=True)
        self._thread.start()

    def _sync(self, text: str) -> None:
        for f in self.files:
            os.fsync(f.fileno())
        if self.path is not None:
            write_atomic(self.path, text)

    def _loop(self) -> None:
        while (text := self._jobs.get()) is not None:
            try:
                self._sync(text)
            except OSError as exc:
                self._error = exc
                return

    def check(self) -> None:
        """Raise the thread's ``OSError``, if it had one."""
        if self._error is not None:
            raise self._error

    def submit(self, text: str) -> None:
        self.check()
        try:
            self._jobs.put_nowait(text)
        except queue.Full:  # the last one is still being written
            pass

    def close(self, text: str | None = None) -> None:
        """Stop the thread; then write ``text`` (if given) in this thread."""
        while self._thread.is_alive():
            try:
                self._jobs.put(None, timeout=0.1)
                break
            except queue.Full:  # the thread is writing the last job (or died on an error)
                continue
        self._thread.join()
        self.check()
        if text is not None:
            self._sync(text)


def stats_text(stats: dict[str, Any], *, complete: bool, reason: str) -> str:
    """The stats JSON with ``"complete"`` and ``"reason"`` last.

    >>> print(stats_text({"n": 1}, complete=False, reason="running"))
    {
      "n": 1,
      "complete": false,
      "reason": "running"
    }
    <BLANKLINE>
    """
    return json.dumps(dict(stats, complete=complete, reason=reason), indent=2) + "\n"


class PeriodicStats:
    """The stats JSON of a process that runs until it is stopped (``remote``, ``relay``),
    rewritten as it runs, and the flushes of its logs (``path`` ``None``: the logs only).

    :meth:`tick`, called by the adapter's loop at each wake-up, flushes ``files`` and, every
    ``every`` wall s (or 50 times the wall time the last stats took, whichever is longer: at
    most 2 % of the loop), hands ``stats_of()`` with ``"complete": false, "reason":
    "running"`` to a :class:`Syncer`, which fsyncs the files and rewrites ``path``.

    >>> import os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "s.json")
    >>> p = PeriodicStats(path, lambda: {"n": 1}, every=0.0)
    >>> p.tick(); p.close(complete=True, reason="stopped (SIGTERM)")
    >>> json.loads(open(path).read())["reason"]
    'stopped (SIGTERM)'
    """

    def __init__(
        self,
        path: str | Path | None,
        stats_of: Callable[[], dict[str, Any]],
        files: Sequence[IO[str]] = (),
        *,
        every: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._stats_of, self._files, self._every, self._clock = stats_of, files, every, clock
        self._path = path
        self._syncer = Syncer(path, files)
        self._next = clock()

    def tick(self) -> None:
        for f in self._files:
            f.flush()
        now = self._clock()
        if now >= self._next:
            text = (
                ""
                if self._path is None
                else stats_text(self._stats_of(), complete=False, reason="running")
            )
            cost = self._clock() - now
            self._next = now + max(self._every, 50 * cost)
            self._syncer.submit(text)

    def close(self, *, complete: bool, reason: str) -> None:
        """The final stats (the files are flushed and fsynced first)."""
        for f in self._files:
            f.flush()
        final = (
            ""
            if self._path is None
            else stats_text(self._stats_of(), complete=complete, reason=reason)
        )
        self._syncer.close(final)
