"""The real-time tests' one helper: start ``dualrate`` commands as processes, read the address
they listen on, stop them; a remote on a thread; wait for a condition with a deadline; and
what a receiver must have refused, from the relay's decision log.

Every test that uses it is marked ``realtime`` (``pytest -m "not realtime"`` leaves them out).
Their assertions must hold under any load of the machine: they compare what the processes'
own logs and stats count, never how fast something happened.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any

import pytest

from dualrate.runtime.blackchannel import new_session
from dualrate.runtime.children import _read_address
from dualrate.runtime.remote import RemoteServer
from dualrate.runtime.remote_plants import default_wait_lr
from dualrate.runtime.remote_session import RemoteSession
from dualrate.scenarios import load_scenario
from dualrate.strategies import get

CLI = [sys.executable, "-m", "dualrate.cli"]
SCALE = 0.25
"""Wall seconds per scenario second of the real-time tests: 4 s of scenario time last 1 s."""

realtime = pytest.mark.realtime


def default_sigint() -> None:
    # A shell without job control starts background jobs with SIGINT ignored, and a child
    # inherits that: the processes of a test take Ctrl-C as a terminal would send it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args: Sequence[str], stdin: bool = False) -> subprocess.Popen[str]:
    """``dualrate ARGS`` as a child process with stdout and stderr piped (and stdin, if
    ``stdin``), SIGINT at its default whatever the test runner inherited."""
    return subprocess.Popen(
        [*CLI, *args],
        stdin=subprocess.PIPE if stdin else None,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )


def run(args: Sequence[str], timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``dualrate ARGS`` to its end, output captured."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def address(p: subprocess.Popen[str], timeout: float = 60.0) -> str:
    """The ``HOST:PORT`` a child prints as ``... listening on HOST:PORT`` on its first line
    (the experiment's reader; a child that exits first fails with its stderr)."""
    return _read_address("child", p, lambda: p.stderr.read() if p.stderr else "", timeout)


def stop(p: subprocess.Popen[str], timeout: float = 20.0) -> int:
    """SIGTERM, then SIGKILL (and a failure) if it does not exit within ``timeout`` s."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5)
        raise


class Processes:
    """Children that are all stopped when the ``with`` block ends, whatever happened."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, args: Sequence[str], stdin: bool = False) -> subprocess.Popen[str]:
        p = start(args, stdin)
        self.procs.append(p)
        return p

    def __enter__(self) -> Processes:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.kill()
                p.wait(5)
            for f in (p.stdin, p.stdout, p.stderr):
                if f is not None:
                    f.close()


def local_args(
    tmp: Path,
    remote: str,
    duration: float,
    *,
    key: Path | None = None,
    name: str = "l",
    strategy: str = "di-p",
    scale: float = SCALE,
) -> list[str]:
    """``local`` arguments writing ``tmp/NAME.csv`` and ``tmp/NAME.json`` (``key`` ``None``:
    ``--insecure``)."""
    keyed = ["--insecure"] if key is None else ["--key-file", str(key)]
    return [
        "local",
        "--strategy",
        strategy,
        "--remote",
        remote,
        *keyed,
        "--duration",
        str(duration),
        "--time-scale",
        str(scale),
        "--log",
        str(tmp / f"{name}.csv"),
        "--stats",
        str(tmp / f"{name}.json"),
    ]


def children_of(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (``/proc``; a process that ends meanwhile is
    left out)."""
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d.name))
    return kids


def wait_for(cond: Callable[[], object], timeout: float = 60.0) -> None:
    """Until ``cond()`` is true; fails after ``timeout`` s (a bound for a loaded machine)."""
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


CORRUPTION = {"size", "magic", "version", "insecure", "secure", "tag", "length", "value"}
"""The decoder's refusals: what a corrupted or made-up datagram is refused as."""


def expected_refusals(
    records: Sequence[dict[str, Any]], direction: str, received: int | None = None
) -> dict[str, int]:
    """What the receiver of ``direction`` must count, from the relay's decision records.

    The relay sends in the order of ``send_time``; the receiver read the first ``received``
    of those emissions (all of them by default). Among them: a corrupted copy is refused by
    the decoder (``corrupt``); of a datagram's intact copies the first is taken or refused
    by the node's period check (``intact`` counts these datagrams; ``reordered`` those whose
    first intact copy was held back, which arrives after its period), a later one is a
    ``replay``.
    """
    sent = [r for r in records if r["direction"] == direction and r["action"] != "lost"]
    sent = sorted(sent, key=lambda r: r["send_time"])  # stable: ties keep the log's order
    if received is not None:
        sent = sent[:received]
    out = {"corrupt": 0, "replay": 0, "intact": 0, "reordered": 0}
    first: set[int] = set()
    for r in sent:
        if "corrupted" in r["action"]:
            out["corrupt"] += 1
        elif r["seq"] in first:
            out["replay"] += 1
        else:
            first.add(r["seq"])
            out["intact"] += 1
            out["reordered"] += r["action"].startswith("reordered")
    return out


def refusals(stats: dict[str, Any]) -> dict[str, int]:
    """A receiver's counts in the terms of :func:`expected_refusals`."""
    rej = stats["rejected"]
    return {
        "corrupt": sum(v for r, v in rej.items() if r in CORRUPTION),
        "replay": rej.get("replay", 0),
        "intact": stats["accepted"] + rej.get("late", 0) + rej.get("early", 0),
    }


@contextmanager
def remote_thread(
    key: bytes | None,
    port: int = 0,
    *,
    scenario: str = "experiment",
    strategy: str = "di-p",
    scale: float = SCALE,
) -> Iterator[tuple[RemoteServer, socket.socket, tuple[str, int]]]:
    """A remote on a thread of this process (it starts at once, where a ``dualrate remote``
    process takes seconds to import); its socket is closed at the end, as when the process
    is killed. The waiting time is the command's default."""
    sc = load_scenario(scenario)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    session = RemoteSession(
        sc.system(),
        get(strategy),
        key,
        wait_lr=default_wait_lr(sc.config, sc.network.delay.upper),
        session_id=new_session(),
        time_scale=scale,
    )
    server = RemoteServer(session, sock)
    done = threading.Event()
    th = threading.Thread(target=server.run, args=(done.is_set, 300.0))
    th.start()
    try:
        yield server, sock, sock.getsockname()
    finally:
        done.set()
        th.join(10)
        sock.close()


def answered(server: RemoteServer, n: int) -> bool:
    """Whether the remote has had ``n`` measurements of one plant."""
    return any(st.recv_lr >= n for st in list(server.session.plants.values()))


def udp_drops(port: int) -> int:
    """Datagrams the kernel dropped at the UDP socket bound to ``port`` on 127.0.0.1 (its
    receive queue was full), from ``/proc/net/udp``; 0 if there is no such socket."""
    want = f"0100007F:{port:04X}"
    with open("/proc/net/udp") as f:
        for line in f.readlines()[1:]:
            fields = line.split()
            if fields[1] == want:
                return int(fields[-1])
    return 0
