"""The child processes of an experiment (``python -m dualrate.cli ...``): started with
their stderr in a file, read for the line that says they are up, stopped with SIGTERM."""

from __future__ import annotations

import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO

STDIN_GRACE = 2.0
"""Wall seconds a child still reading its stdin (a local waiting for its instant) has to exit
on its own once the stdin is closed, before it is sent SIGTERM (which would reach it while it
exits)."""


class ChildError(RuntimeError):
    """A child process failed; the message names it and quotes its last stderr line."""


class Children:
    """The child processes of an experiment; :meth:`stop_all` ends every one of them."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen[str], IO[str]]] = []

    def start(
        self, name: str, args: Sequence[str], err_path: Path, *, stdin: bool = False
    ) -> subprocess.Popen[str]:
        """``dualrate ARGS``: stdout a pipe, stderr to ``err_path``, stdin a pipe or none."""
        err = open(err_path, "w")
        p = subprocess.Popen(
            [sys.executable, "-m", "dualrate.cli", *args],
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            start_new_session=True,  # Ctrl-C reaches the parent only; it shuts children down
        )
        self.procs.append((name, p, err))
        return p

    def stop(self, p: subprocess.Popen[str], timeout: float = 5.0) -> int:
        """SIGTERM, then SIGKILL after ``timeout`` s; returns the exit code."""
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout)
        return int(p.returncode)

    def stop_all(self) -> None:
        for _, p, err in reversed(self.procs):
            if p.stdin is not None and not p.stdin.closed:
                try:  # a local still waiting for its instant reads the end of it and exits
                    p.stdin.close()
                    p.wait(STDIN_GRACE)
                except (BrokenPipeError, subprocess.TimeoutExpired):
                    pass
            self.stop(p)
            if p.stdout is not None:
                p.stdout.close()
            err.close()
        self.procs.clear()


def _read_line(
    name: str,
    p: subprocess.Popen[str],
    err: Path | Callable[[], str],
    marker: str,
    timeout: float,
) -> str:
    """The first line of the child's stdout with ``marker`` in it; :class:`ChildError` if it
    exits, or prints none in ``timeout`` s, quoting ``err``: the last line of that stderr
    file, or what the callable returns (a test's piped stderr)."""
    assert p.stdout is not None
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ready, _, _ = select.select([p.stdout], [], [], 0.1)
        if ready:
            line = p.stdout.readline()
            if marker in line:
                return line
            if line == "":
                break
        if p.poll() is not None:
            break
    why = err() if callable(err) else _last_line(err)
    raise ChildError(f"{name} did not start: {why}")


def _read_address(
    name: str, p: subprocess.Popen[str], err: Path | Callable[[], str], timeout: float
) -> str:
    """The ``HOST:PORT`` a child prints as ``... listening on HOST:PORT...`` on its first line."""
    line = _read_line(name, p, err, "listening on ", timeout)
    return line.split("listening on ", 1)[1].split()[0].rstrip(",")


def _last_line(path: Path) -> str:
    try:
        lines = [s for s in path.read_text().splitlines() if s.strip()]
    except OSError:
        return "(no stderr)"
    return lines[-1] if lines else "(no stderr)"
