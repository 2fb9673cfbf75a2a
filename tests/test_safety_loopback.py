"""Fault injection over real UDP on loopback: restarts, a junk flood, a hostile relay, old sessions.

Kept short with the time scale 0.25 (wall s per scenario s): 4 s of scenario time last 1 s.
Every test here uses a key (a fresh one per test) and checks the counters of the issue's
``--stats`` keys (``received``, ``accepted``, ``rejected``, ``applied``).
"""

from __future__ import annotations

import csv
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from dualrate.runtime import protocol as P
from dualrate.runtime.experiment import rt_priority_available
from dualrate.runtime.keys import write_key
from dualrate.runtime.remote import RemoteServer
from dualrate.scenarios import load_scenario
from dualrate.strategies import get

SCALE = 0.25
CLI = [sys.executable, "-m", "dualrate.cli"]
CORRUPTION = {"tag", "magic", "version", "kind", "insecure", "secure", "length", "value"}


def start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def address(p: subprocess.Popen[str], timeout: float = 30.0) -> str:
    assert p.stdout is not None
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r, _, _ = select.select([p.stdout], [], [], 0.1)
        if r:
            line = p.stdout.readline()
            if "listening on " in line:
                return line.split("listening on ")[1].split()[0].rstrip(",")
        assert p.poll() is None, p.stderr.read() if p.stderr else ""
    raise AssertionError("child did not print its address")


def stop(p: subprocess.Popen[str]) -> int:
    p.send_signal(signal.SIGTERM)
    try:
        return p.wait(10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5)
        raise


def local_args(tmp: Path, remote: str, key: Path, duration: float, name: str = "l") -> list[str]:
    return [
        "local",
        "--strategy",
        "di-p",
        "--remote",
        remote,
        "--key-file",
        str(key),
        "--duration",
        str(duration),
        "--time-scale",
        str(SCALE),
        "--log",
        str(tmp / f"{name}.csv"),
        "--stats",
        str(tmp / f"{name}.json"),
    ]


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def wait_for(cond: Any, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


# -- a restart of the remote ---------------------------------------------------------------


def test_remote_killed_for_5_s_predictions_then_fallback_then_recovery(tmp_path: Path) -> None:
    """SIGKILL the remote, wait 5 s of scenario time (1.25 s wall), start a new one on the
    same port. The outage in the log is longer by the new process's start-up."""
    key = tmp_path / "k"
    write_key(key)
    rargs = ["remote", "--strategy", "di-p", "--key-file", str(key), "--time-scale", str(SCALE)]
    r1 = start([*rargs, "--listen", "127.0.0.1:0"])
    raddr = address(r1)
    loc = start(local_args(tmp_path, raddr, key, 36.0))
    r2 = None
    try:
        time.sleep(3.0)  # the local is up (start-up ~1-2 s) and in closed loop
        assert loc.poll() is None
        r1.kill()
        r1.wait(5)
        time.sleep(5.0 * SCALE)
        r2 = start([*rargs, "--listen", raddr])
        address(r2)
        _, err = loc.communicate(timeout=60)
    finally:
        if loc.poll() is None:
            loc.kill()
        for p in (r1, r2):
            if p is not None and p.poll() is None:
                stop(p)
    assert loc.returncode == 0, err
    assert "Traceback" not in err
    log = rows(tmp_path / "l.csv")
    H = load_scenario("experiment").config.horizon
    lost = [int(r["rl_lost"]) for r in log]
    k0 = lost.index(1)  # the first period without a control packet
    k1 = lost.index(0, k0)  # the first period with a packet of the new remote session
    src = [r["source"] for r in log]
    assert all(s == "actual" for s in src[:k0])
    assert src[k0 : k0 + H] == ["predicted"] * H  # rides on the estimates for H periods
    assert set(src[k0 + H : k1]) == {"fallback"}  # then the fallback
    assert (k1 - k0) * 0.2 >= 5.0
    assert src[k1] == "actual"  # recovered in the period of the first valid packet
    assert set(src[k1:]) == {"actual"}
    lines = [s for s in err.splitlines() if "fallback" in s]
    assert lines[0].startswith(f"dualrate local: k={k0 + H} ") and "fallback 'hold'" in lines[0]
    assert lines[1].startswith(f"dualrate local: k={k1} ") and "leaves fallback" in lines[1]
    st = json.loads((tmp_path / "l.json").read_text())
    assert st["sessions"] == 2
    # A restart under load may deliver a packet after its period ended: that one is refused as
    # late (never applied as actual); nothing else may be refused.
    assert set(st["rejected"]) <= {"late"} and st["rejected"].get("late", 0) <= 2, st["rejected"]
    print(
        f"remote restart: last actual k={k0 - 1}, predicted k={k0}..{k0 + H - 1}, fallback "
        f"k={k0 + H}..{k1 - 1} ({(k1 - k0) * 0.2:.1f} s scenario without packets), actual "
        f"again at k={k1}; applied {st['applied']}"
    )


# -- a flood of junk -----------------------------------------------------------------------


def junk_pool(n: int, plant_id: int, rng: Any) -> list[bytes]:
    """Random bytes, and well-formed control packets with a random tag (the costly path)."""
    out = []
    for i in range(n):
        if i % 2:
            out.append(os.urandom(int(rng.integers(1, 600))))
        else:
            d = P.Datagram.control(
                plant_id=plant_id,
                session=int(rng.integers(0, 2**63)),
                seq=int(rng.integers(0, 2**32)),
                k=int(rng.integers(0, 1000)),
                sent_at=0.0,
                u_pi=(1.0, 1.0, 1.0, 1.0),
                measured=True,
            )
            out.append(P.encode(d, KEY_JUNK)[: -P.TAG_SIZE] + os.urandom(P.TAG_SIZE))
    return out


KEY_JUNK = os.urandom(32)


def test_junk_flood_at_10000_per_s_genuine_packets_still_accepted(tmp_path: Path) -> None:
    """The junk comes from the remote's own socket (a connected socket would drop any other
    source in the kernel), so every datagram reaches the local's receive path."""
    import numpy as np

    sc = load_scenario("experiment")
    key_file = tmp_path / "k"
    key = write_key(key_file)
    rsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rsock.bind(("127.0.0.1", 0))
    server = RemoteServer(
        sc.config, sc.model, get("di-p"), sc.reference, rsock, key, wait_lr=0.08, time_scale=SCALE
    )
    done = threading.Event()
    th = threading.Thread(target=server.run, args=(done.is_set, 60.0))
    th.start()
    pool = junk_pool(4000, 1, np.random.default_rng(5))
    prio = rt_priority_available()
    host, port = rsock.getsockname()
    args = local_args(tmp_path, f"{host}:{port}", key_file, 20.0)
    loc = start([*args, "--rt-priority", str(prio)])
    sent = 0
    try:
        wait_for(lambda: server.plants, 30.0)
        addr = next(iter(server.plants.values())).addr
        time.sleep(0.5)
        t0 = time.monotonic()
        for batch in range(300):  # 3 s at 100 datagrams every 10 ms
            for i in range(100):
                rsock.sendto(pool[(batch * 100 + i) % len(pool)], addr)
                sent += 1
            rest = t0 + (batch + 1) * 0.01 - time.monotonic()
            if rest > 0:
                time.sleep(rest)
        rate = sent / (time.monotonic() - t0)
        assert loc.poll() is None, "the flood must end before the local does"
        _, err = loc.communicate(timeout=60)
    finally:
        if loc.poll() is None:
            loc.kill()
        done.set()
        th.join(10)
        rsock.close()
    assert loc.returncode == 0, err
    st = json.loads((tmp_path / "l.json").read_text())
    periods = st["periods"]
    assert sum(st["rejected"].values()) == sent  # every junk datagram refused and counted
    assert set(st["rejected"]) <= CORRUPTION | {"size"}
    # every genuine packet accepted and applied in its own period
    assert st["accepted"] == st["packets"]["applied_rl"] == periods == 100
    assert st["sources"] == {"actual": periods}
    bar = 0.5 * sc.config.timing.T * SCALE * 1e3  # the loopback runtime test's bar, ms
    print(
        f"junk flood: {sent} datagrams at {rate:.0f}/s, refused {st['rejected']}; "
        f"lateness {st['lateness_ms']} (SCHED_FIFO {prio}); bar p99 < {bar} ms"
    )
    assert rate > 9000
    assert st["lateness_ms"]["p99"] < bar


# -- a hostile relay -----------------------------------------------------------------------


def expected_from_relay_log(path: Path, direction: str, until: float) -> dict[str, int]:
    """What the receiver of ``direction`` must refuse, from the relay's decision log.

    For each datagram (its copies), in the order the relay sent them: a corrupted copy is a
    corruption; of the intact copies the first is accepted (or ``late`` when it is a
    reordered one: held a period more, it arrives after its period), the second a replay.
    """
    groups: dict[int, list[dict[str, Any]]] = {}
    with open(path) as f:
        for line in f:
            rec = json.loads(line)
            if rec["direction"] == direction and rec["action"] != "lost":
                if rec["send_time"] < until:
                    groups.setdefault(rec["seq"], []).append(rec)
    out = {"corrupt": 0, "replay": 0, "late": 0}
    for copies in groups.values():
        intact = []
        for c in sorted(copies, key=lambda c: c["send_time"]):
            if "corrupted" in c["action"]:
                out["corrupt"] += 1
            else:
                intact.append(c)
        if intact:
            out["late"] += "reordered" in intact[0]["action"]
            out["replay"] += len(intact) - 1
    return out


def test_relay_duplicates_reorders_and_corruptions_are_refused_and_counted(
    tmp_path: Path,
) -> None:
    key = tmp_path / "k"
    write_key(key)
    common = ["--time-scale", str(SCALE), "--scenario", "experiment"]
    remote = start(
        [
            "remote",
            "--strategy",
            "di-p",
            "--listen",
            "127.0.0.1:0",
            "--key-file",
            str(key),
            "--stats",
            str(tmp_path / "remote.json"),
            *common,
        ]
    )
    relay = None
    try:
        raddr = address(remote)
        relay = start(
            [
                "relay",
                "--listen",
                "127.0.0.1:0",
                "--to",
                raddr,
                "--seed",
                "3",
                "--duplicate",
                "25",
                "--reorder",
                "15",
                "--corrupt",
                "20",
                "--log",
                str(tmp_path / "relay.jsonl"),
                *common,
            ]
        )
        laddr = address(relay)
        res = subprocess.run(
            [*CLI, *local_args(tmp_path, laddr, key, 30.0)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        time.sleep(0.5)  # the last measurements reach the remote
    finally:
        codes = [stop(relay) if relay is not None else None, stop(remote)]
    assert codes == [0, 0]
    assert res.returncode == 0, res.stderr
    st = json.loads((tmp_path / "l.json").read_text())
    rs = json.loads((tmp_path / "remote.json").read_text())
    log = tmp_path / "relay.jsonl"
    end = st["mono_end"]
    # rl: what reached the local before it ended; the bounds allow for datagrams in flight
    lo = expected_from_relay_log(log, "rl", end - 0.02)
    hi = expected_from_relay_log(log, "rl", end + 0.02)
    got = {
        "corrupt": sum(v for r, v in st["rejected"].items() if r in CORRUPTION),
        "replay": st["rejected"].get("replay", 0),
        "late": st["rejected"].get("late", 0),
    }
    for what in got:
        assert lo[what] <= got[what] <= hi[what], (what, got, lo, hi)
    assert set(st["rejected"]) <= CORRUPTION | {"replay", "late"}
    # lr: every measurement the relay sent reached the remote (it outlived the local)
    want = expected_from_relay_log(log, "lr", float("inf"))
    got_r = {
        "corrupt": sum(v for r, v in rs["rejected"].items() if r in CORRUPTION),
        "replay": rs["rejected"].get("replay", 0),
        "late": rs["rejected"].get("late", 0),
    }
    assert got_r == want
    assert min(*got.values(), *got_r.values()) > 0, "each kind should occur at this seed"
    print(f"hostile relay: local refused {st['rejected']}, remote refused {rs['rejected']}")


# -- old sessions after restarts -----------------------------------------------------------


class Tap:
    """A socket that keeps a copy of what passes through it."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.sent: list[bytes] = []
        self.received: list[bytes] = []

    def fileno(self) -> int:
        return self.sock.fileno()

    def setblocking(self, flag: bool) -> None:
        self.sock.setblocking(flag)

    def sendto(self, data: bytes, addr: Any) -> int:
        self.sent.append(data)
        return self.sock.sendto(data, addr)

    def recvfrom(self, n: int) -> tuple[bytes, Any]:
        data, addr = self.sock.recvfrom(n)
        self.received.append(data)
        return data, addr


def test_packets_of_an_old_session_are_refused_after_a_restart(tmp_path: Path) -> None:
    """Remote restart (R1 -> R2 on the same socket) replayed to the local; local restart
    (L1 -> L2) replayed to the remote. Genuine, tagged packets, only their session is old.
    L2 is stopped by SIGTERM and still writes its stats."""
    sc = load_scenario("experiment")
    key_file = tmp_path / "k"
    key = write_key(key_file)
    rsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rsock.bind(("127.0.0.1", 0))
    host, port = rsock.getsockname()

    def serve(tap: Tap) -> tuple[RemoteServer, threading.Event, threading.Thread]:
        srv = RemoteServer(
            sc.config,
            sc.model,
            get("di-p"),
            sc.reference,
            tap,  # type: ignore[arg-type]
            key,
            wait_lr=0.08,
            time_scale=SCALE,
        )
        ev = threading.Event()
        th = threading.Thread(target=srv.run, args=(ev.is_set, 60.0))
        th.start()
        return srv, ev, th

    t1, t2 = Tap(rsock), Tap(rsock)
    r1, done1, th1 = serve(t1)
    l1 = start(local_args(tmp_path, f"{host}:{port}", key_file, 16.0, "l1"))
    l2 = None
    done2 = None
    th2 = None
    try:
        wait_for(lambda: len(t1.sent) >= 10, 30.0)
        done1.set()
        th1.join(10)
        r2, done2, th2 = serve(t2)
        assert r2.session > r1.session
        wait_for(lambda: len(t2.sent) >= 5, 30.0)
        addr = next(iter(r2.plants.values())).addr
        old_rl = t1.sent[:10]
        for data in old_rl:
            rsock.sendto(data, addr)
        _, err1 = l1.communicate(timeout=60)
        old_lr = list(t1.received)  # L1's measurements, all of session L1
        l2 = start(local_args(tmp_path, f"{host}:{port}", key_file, 40.0, "l2"))
        s1 = P.decode(old_lr[0], key).session
        wait_for(lambda: (r2.channel.session_of(1) or 0) > s1, 30.0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            for data in old_lr:
                attacker.sendto(data, (host, port))
        time.sleep(0.5)
        assert l2.poll() is None
        l2.send_signal(signal.SIGTERM)
        _, err2 = l2.communicate(timeout=30)
    finally:
        for p in (l1, l2):
            if p is not None and p.poll() is None:
                p.kill()
        done1.set()
        if done2 is not None:
            done2.set()
        for th in (th1, th2):
            if th is not None:
                th.join(10)
        rsock.close()
    assert l1.returncode == 0, err1
    st1 = json.loads((tmp_path / "l1.json").read_text())
    assert st1["rejected"] == {"old-session": len(old_rl)} and st1["sessions"] == 2
    src = [r["source"] for r in rows(tmp_path / "l1.csv")]
    assert src.count("actual") >= len(src) - 2  # the switch costs at most a period or two
    assert l2.returncode == 0, err2  # SIGTERM: a clean stop
    st2 = json.loads((tmp_path / "l2.json").read_text())
    assert 0 < st2["periods"] < 200 and st2["accepted"] > 0
    assert set(st2) >= {"received", "accepted", "rejected", "applied"}
    rej = r2.channel.stats.rejected
    assert rej == {"old-session": len(old_lr)}
    assert st2["sources"].get("actual", 0) >= st2["periods"] - 1  # L2 served at once
    print(
        f"old sessions: local refused {st1['rejected']}, remote refused {rej}; "
        f"L2 stopped by SIGTERM after {st2['periods']} periods"
    )


# -- keys ----------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["missing", "short", "unreadable"])
def test_bad_key_file_is_one_line_and_exit_2(tmp_path: Path, case: str) -> None:
    path = tmp_path / "key"
    if case == "short":
        path.write_bytes(os.urandom(16))
    elif case == "unreadable":
        path.mkdir()  # a directory cannot be read as a file, also not by root
    res = subprocess.run(
        [*CLI, *local_args(tmp_path, "127.0.0.1:9", path, 1.0)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "--key-file" in res.stderr, res.stderr
