"""``dualrate remote --workers 2``: plants from many source ports are served by both
workers, each plant by one; the summed stats agree with what the senders sent and got; no
worker outlives its parent."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import time
from pathlib import Path

import rt
from dualrate.runtime import protocol as P
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.scenarios import load_scenario
from dualrate.strategies import get

PLANTS = 16
PERIODS = 5


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _workers(pid: int, n: int) -> list[int]:
    end = time.monotonic() + 30
    while time.monotonic() < end:
        kids = rt.children_of(pid)
        if len(kids) >= n:
            return kids
        time.sleep(0.05)
    raise AssertionError("the workers did not start")


def _remote(tmp_path: Path) -> tuple[rt.subprocess.Popen[str], tuple[str, int]]:
    p = rt.start(
        ["remote", "--scenario", "paper", "--listen", "127.0.0.1:0", "--insecure"]
        + ["--workers", "2", "--stats", str(tmp_path / "remote.json")]
    )
    host, port = rt.address(p).split(":")
    return p, (host, int(port))


@rt.realtime
def test_two_workers_serve_plants_of_many_source_ports(tmp_path: Path) -> None:
    p, addr = _remote(tmp_path)
    fingerprint = Fingerprint.of(load_scenario("paper").system(), get("di-p")).digest
    socks = []
    try:
        for pid in range(1, PLANTS + 1):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.connect(addr)
            socks.append(s)
            for k in range(PERIODS):
                d = P.Datagram.measurement(
                    plant_id=pid, session=100 + pid, seq=k, k=k, sent_at=0.0, y=0.0,
                    x=(0.0, 0.0), u_last=0.0, fingerprint=fingerprint,
                )  # fmt: skip
                s.send(P.encode(d, None))
        answers = [0] * PLANTS
        end = time.monotonic() + 60
        while sum(answers) < PLANTS * PERIODS and time.monotonic() < end:
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                d = P.decode(s.recv(P.MAX_SIZE), None)
                answers[d.plant_id - 1] += d.measured
        assert rt.stop(p) == 0
    finally:
        for s in socks:
            s.close()
        if p.poll() is None:
            p.kill()
    st = json.loads((tmp_path / "remote.json").read_text())
    assert answers == [PERIODS] * PLANTS
    assert st["packets"]["recv_lr"] == PLANTS * PERIODS == st["applied"]["actual"]
    assert sum(w["packets"]["recv_lr"] for w in st["workers"]) == PLANTS * PERIODS
    assert len(st["workers"]) == 2 and all(w["plants"] > 0 for w in st["workers"])
    # each plant in one worker: the workers' plants add up to the distinct plants
    assert sum(w["plants"] for w in st["workers"]) == len(st["plants"]) == PLANTS
    assert all(v["recv_lr"] == PERIODS for v in st["plants"].values())


@rt.realtime
def test_sigterm_stops_every_worker(tmp_path: Path) -> None:
    p, _ = _remote(tmp_path)
    workers = _workers(p.pid, 2)
    assert rt.stop(p) == 0
    st = json.loads((tmp_path / "remote.json").read_text())
    assert sorted(w["pid"] for w in st["workers"]) == sorted(workers)
    assert not any(_alive(w) for w in workers)


@rt.realtime
def test_workers_end_when_their_parent_is_killed(tmp_path: Path) -> None:
    p, _ = _remote(tmp_path)
    workers = _workers(p.pid, 2)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(10)
    end = time.monotonic() + 20
    while any(_alive(w) for w in workers) and time.monotonic() < end:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)
