"""Fault injection over real UDP on loopback: an outage of the remote, a junk flood, a
hostile relay, a stop by SIGTERM.

At time scale 0.25 (wall s per scenario s), keyed (a fresh key per test), DI-P. The same
faults are injected in memory, with exact counts, in ``test_safety.py`` and
``test_runtime_sessions.py``; here the processes run on the wall clock of a machine that may
be busy, so a control packet may come late. Each assertion compares what the runs' own logs
and stats count (a period that is not ``actual`` had no packet in time; a genuine packet is
taken or refused as late), never how fast something happened.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rt
from dualrate.cli import main
from dualrate.runtime import protocol as P
from dualrate.runtime.keys import write_key
from dualrate.runtime.realtime import rt_priority_available
from dualrate.runtime.tags import TAG_SIZE
from dualrate.scenarios import load_scenario

SCALE = rt.SCALE
CORRUPTION = rt.CORRUPTION


def read_log(path: Path) -> list[dict[str, Any]]:
    """The local's ``--log`` with typed ``rl_lost`` and ``tau``."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [
        {
            "k": int(r["k"]),
            "source": r["source"],
            "rl_lost": r["rl_lost"] == "1",
            "tau": float(r["tau"]) if r["tau"] else float("nan"),
        }
        for r in rows
    ]


def explained(st: dict[str, Any], log: list[dict[str, Any]]) -> None:
    """DI: a period is ``actual`` exactly when its control packet came in time, and the log
    and the stats count the same: packets taken = accepted = periods with a packet."""
    assert [r["source"] == "actual" for r in log] == [not r["rl_lost"] for r in log]
    lost = sum(r["rl_lost"] for r in log)
    assert st["periods"] == len(log) and st["rl_lost"] == lost
    assert st["sources"] == dict(Counter(r["source"] for r in log))
    assert st["accepted"] == st["packets"]["recv_rl"] == st["packets"]["applied_rl"]
    assert st["accepted"] == len(log) - lost
    assert st["received"] == st["accepted"] + sum(st["rejected"].values())
    # a late packet is the packet of a period that did without it
    assert st["rejected"].get("late", 0) <= lost


# -- an outage of the remote ---------------------------------------------------------------


@rt.realtime
def test_remote_killed_for_5_s_predictions_then_fallback_then_recovery(tmp_path: Path) -> None:
    """The remote's socket closes (as when its process is killed), and 5 s of scenario time
    (1.25 s wall) later a new remote (a new session) binds the same port. The periods whose
    measurement went out while no remote was there have no control packet; that outage runs
    H periods on the estimates, then the fallback, and ends in the period of the first
    packet of the new remote. Elsewhere a period that is not actual had its packet late."""
    key_file = tmp_path / "k"
    key = write_key(key_file)
    NT, H = 0.2, load_scenario("experiment").config.horizon
    with rt.Processes() as procs:
        with rt.remote_thread(key) as (srv1, _, (host, port)):
            loc = procs.start(rt.local_args(tmp_path, f"{host}:{port}", 20.0, key=key_file))
            rt.wait_for(lambda: rt.answered(srv1, 10))
        t_dead = time.monotonic()  # the first remote's socket is closed
        time.sleep(5.0 * SCALE)
        t_restart = time.monotonic()
        with rt.remote_thread(key, port):
            _, err = loc.communicate(timeout=120)
    assert loc.returncode == 0, err
    assert "Traceback" not in err
    log = read_log(tmp_path / "l.csv")
    st = json.loads((tmp_path / "l.json").read_text())
    explained(st, log)
    assert set(st["rejected"]) <= {"late"} and st["sessions"] == 2, st["rejected"]
    # periods that surely began (and sent) in the outage: a period start at or after t_dead
    # whose measurement, sent at most the worst lateness (and a period) later, left before
    # t_restart
    late_max = st["lateness_ms"]["max"] / 1e3
    start = st["mono_start"]
    surely = [
        k
        for k in range(len(log))
        if start + k * NT * SCALE >= t_dead and start + (k + 1) * NT * SCALE + late_max <= t_restart
    ]
    assert len(surely) > H, (surely, late_max)
    lost = [r["rl_lost"] for r in log]
    assert all(lost[k] for k in surely)
    k0 = surely[0]
    while k0 > 0 and lost[k0 - 1]:
        k0 -= 1
    k1 = surely[-1]
    while lost[k1]:
        k1 += 1
    src = [r["source"] for r in log]
    assert src[k0 : k0 + H] == ["predicted"] * H  # rides on the estimates for H periods
    assert set(src[k0 + H : k1]) == {"fallback"}  # then the fallback
    assert src[k1] == "actual"  # recovered in the period of the first valid packet
    changes = [(c["k"], c["change"]) for c in st["fallback_changes"]]
    assert (k0 + H, "enter") in changes and (k1, "leave") in changes
    lines = [s for s in err.splitlines() if "fallback" in s]
    assert any(s.startswith(f"dualrate local: k={k0 + H} ") and "'hold'" in s for s in lines)
    assert any(s.startswith(f"dualrate local: k={k1} ") and "leaves" in s for s in lines)
    print(
        f"remote outage: predicted k={k0}..{k0 + H - 1}, fallback k={k0 + H}..{k1 - 1} "
        f"({(k1 - k0) * NT:.1f} s scenario without packets), actual again at k={k1}; "
        f"late packets {st['rejected']}, applied {st['applied']}"
    )


# -- a flood of junk -----------------------------------------------------------------------


KEY_JUNK = os.urandom(32)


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
            out.append(P.encode(d, KEY_JUNK)[:-TAG_SIZE] + os.urandom(TAG_SIZE))
    return out


@rt.realtime
def test_junk_flood_at_10000_per_s_genuine_packets_still_accepted(tmp_path: Path) -> None:
    """30,000 junk datagrams in 3 s at the local's port, sent from the remote's own socket (a
    connected socket would drop any other source in the kernel). Every one is refused, and
    every genuine packet is taken or, if it came after its period, refused as late."""
    key_file = tmp_path / "k"
    key = write_key(key_file)
    pool = junk_pool(4000, 1, np.random.default_rng(5))
    prio = rt_priority_available()
    sent = 0
    with rt.Processes() as procs, rt.remote_thread(key) as (server, rsock, (host, port)):
        args = rt.local_args(tmp_path, f"{host}:{port}", 20.0, key=key_file)
        loc = procs.start([*args, "--rt-priority", str(prio)])
        rt.wait_for(lambda: rt.answered(server, 2))
        addr = next(iter(server.session.plants.values())).addr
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
        time.sleep(0.2)  # the local empties its queue (or the kernel has dropped the rest)
        dropped = rt.udp_drops(addr[1])  # a queue overflowed while the local could not read
        _, err = loc.communicate(timeout=120)
        assert loc.returncode == 0, err
        st = json.loads((tmp_path / "l.json").read_text())
        genuine_sent = server.session.stats()["plants"][f"1:{st['session']}"]["sent_rl"]
    explained(st, read_log(tmp_path / "l.csv"))
    rejected = st["rejected"]
    junk = sum(v for r, v in rejected.items() if r in CORRUPTION)
    # every junk datagram the local read is refused; the kernel drops what overflows its queue
    assert set(rejected) <= CORRUPTION | {"late"} and 0 <= sent - junk <= dropped
    genuine = st["received"] - junk  # what the local read that was not junk
    assert genuine == st["accepted"] + rejected.get("late", 0) <= genuine_sent
    assert st["periods"] == 100
    # The lateness is reported, not asserted: other real-time processes on a shared machine
    # can hold the cores whatever this loop's priority (a real-time test asserts counts).
    print(
        f"junk flood: {sent} datagrams at {rate:.0f}/s, refused {rejected}, {dropped} dropped "
        f"by the kernel; lateness {st['lateness_ms']} (SCHED_FIFO {prio})"
    )


# -- a hostile relay -----------------------------------------------------------------------


def relay_records(path: Path) -> list[dict[str, Any]]:
    with open(path) as f:
        return [json.loads(line) for line in f]


@rt.realtime
def test_relay_duplicates_reorders_and_corruptions_are_refused_and_counted(
    tmp_path: Path,
) -> None:
    """``--duplicate 25 --reorder 15 --corrupt 20`` on both links, seed 3. The expected
    refusals come from the relay's decision log, over the datagrams each receiver read (the
    first ``received`` the relay sent it): corrupted copies, second copies (``replay``), and
    the first intact copy of each datagram, taken or refused by the node's period check."""
    key_file = tmp_path / "k"
    key = write_key(key_file)
    common = ["--time-scale", str(SCALE), "--scenario", "experiment"]
    with rt.remote_thread(key) as (server, _, (host, port)), rt.Processes() as procs:
        impair = "--seed 3 --duplicate 25 --reorder 15 --corrupt 20".split()
        files = ["--log", str(tmp_path / "relay.jsonl"), "--stats", str(tmp_path / "relay.json")]
        relay = procs.start(
            ["relay", "--listen", "127.0.0.1:0", "--to", f"{host}:{port}", *impair, *files] + common
        )
        res = rt.run(rt.local_args(tmp_path, rt.address(relay), 20.0, key=key_file))
        codes = [rt.stop(relay)]
    rs = server.stats()  # the remote has stopped: its counts are final
    assert codes == [0]
    assert res.returncode == 0, res.stderr
    st = json.loads((tmp_path / "l.json").read_text())
    relay_st = json.loads((tmp_path / "relay.json").read_text())
    records = relay_records(tmp_path / "relay.jsonl")
    explained(st, read_log(tmp_path / "l.csv"))
    for name, stats, direction in (("local", st, "rl"), ("remote", rs, "lr")):
        want = rt.expected_refusals(records, direction, stats["received"])
        assert rt.refusals(stats) == {k: want[k] for k in ("corrupt", "replay", "intact")}, name
        assert set(stats["rejected"]) <= CORRUPTION | {"replay", "late"}, name
        assert min(rt.expected_refusals(records, direction).values()) > 0, "each kind occurs"
    # a reordered control packet is held a period more: it always arrives after its period
    assert (
        st["rejected"].get("late", 0)
        >= rt.expected_refusals(records, "rl", st["received"])["reordered"]
    )
    # the relay sent, or still held, every datagram it did not lose
    emitted = sum(1 for r in records if r["action"] != "lost")
    sends = sum(relay_st[d]["sent"] + relay_st[d]["send_errors"] for d in ("lr", "rl"))
    assert emitted == sends + relay_st["pending"] and relay_st["decisions"] == len(records)
    print(f"hostile relay: local refused {st['rejected']}, remote refused {rs['rejected']}")


# -- a stop by SIGTERM, bad keys -----------------------------------------------------------


@rt.realtime
def test_sigterm_stops_the_local_cleanly_and_its_outputs_are_written(tmp_path: Path) -> None:
    key_file = tmp_path / "k"
    key = write_key(key_file)
    with rt.Processes() as procs, rt.remote_thread(key) as (server, _, (host, port)):
        loc = procs.start(rt.local_args(tmp_path, f"{host}:{port}", 40.0, key=key_file))
        rt.wait_for(lambda: rt.answered(server, 5))  # running: its SIGTERM handler is in place
        loc.send_signal(signal.SIGTERM)
        _, err = loc.communicate(timeout=60)
    assert loc.returncode == 0, err
    st = json.loads((tmp_path / "l.json").read_text())
    log = read_log(tmp_path / "l.csv")
    assert 5 <= st["periods"] < 200
    assert set(st) >= {"received", "accepted", "rejected", "applied"}
    explained(st, log)


@pytest.mark.parametrize("case", ["missing", "short", "unreadable"])
def test_bad_key_file_is_one_line_and_exit_2(
    tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "key"
    if case == "short":
        path.write_bytes(os.urandom(16))
    elif case == "unreadable":
        path.mkdir()  # a directory cannot be read as a file, also not by root
    assert main(rt.local_args(tmp_path, "127.0.0.1:9", 1.0, key=path)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--key-file" in err, err
