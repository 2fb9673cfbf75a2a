"""Capacity of one remote process: many plants at NT = 0.2 s on loopback.

Starts ``dualrate remote`` (DI-P, with a key) as a child process and S sender processes
that together play P plants: each plant sends its measurement every NT at its own phase
(spread evenly over the period), and counts the control packets that come back. Prints the
rates in and out, the losses, the remote's compute time per packet, and the achieved rate
as a ratio of the target rate.

    python benchmarks/remote_capacity.py [--plants 2000] [--senders 2] [--seconds 10]
        [--sensing state|output] [--workers 1]

Loss at the remote = measurements sent that the remote never read, or read in time and did
not answer at once (an answer built from the measurement, ``measured`` flag set). A
measurement that a sender sent later than the remote's waiting time is counted apart
(stale): the remote has already sent that period's estimated packet. ``--rt-priority P``
runs the remote under SCHED_FIFO at P and the senders at P - 5. The scenario is ``experiment``
with ``[sensor] measures`` set by ``--sensing``: ``state`` (default) sends the state,
``output`` (the scenario's own, with its Kalman filter) a position and three applied
pieces, and the remote runs each plant's estimator.

CPU per answered measurement: the user + system time of the remote's processes (the
command and its workers, ``/proc/PID/stat``, the process's own CPU clock) over the load
(from the first send to the last), divided by the answers built from a measurement. The
share answered within the period: answers that reached their sender less than ``NT`` after
it sent the measurement, over the measurements sent. Each sender sends its plants
from ``--sockets`` source ports (default 16; plant i always from the same one), so that the
kernel's ``SO_REUSEPORT`` balancing, by 4-tuple, spreads them. ``--workers N`` runs
``dualrate remote --workers N`` (1: the option is not passed, so that the benchmark also
runs an older remote); ``--batch-window MS`` passes the remote's own (``0``: answer at once;
not given: the remote's default, ``auto``, which batches while the remote is busy).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.keys import load_key, write_key
from dualrate.runtime.protocol import CONTROL, MAX_SIZE, Datagram, encode
from dualrate.runtime.realtime import enter_realtime
from dualrate.scenarios import load_scenario
from dualrate.strategies import get


def sender(
    index: int,
    plant_ids: list[int],
    addr: tuple[str, int],
    key_file: str,
    NT: float,
    seconds: float,
    start: float,
    out: mp.Queue,
    rt_priority: int,
    sensing: str,
    n_socks: int,
    fingerprint: bytes,
) -> None:
    enter_realtime(max(0, rt_priority - 5))  # below the remote: it must not wait for us
    key = load_key(key_file)
    socks = []
    for _ in range(n_socks):  # plant i sends from socks[i % n_socks]: its own source port
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        sock.connect(addr)
        sock.setblocking(False)
        socks.append(sock)
    rx = BlackChannel(key, CONTROL)
    session = 1000 + index
    n = len(plant_ids)
    n_periods = int(seconds / NT)
    # plant i of this sender sends at start + (k + phase_i) NT
    phases = [((i * 2 + index) / (2 * n)) % 1.0 for i in range(n)]
    order = sorted(range(n), key=lambda i: phases[i])
    sent = measured = estimated = in_period = 0
    late_send = 0.0
    seq = 0
    sent_at: dict[tuple[int, int], float] = {}
    latencies: list[float] = []

    def drain(sock: socket.socket) -> None:
        nonlocal measured, estimated, in_period
        while True:
            try:
                data = sock.recv(MAX_SIZE + 1)
            except (BlockingIOError, ConnectionRefusedError):
                return
            now = time.monotonic()
            try:
                d = rx.accept(data)
            except Rejected:
                continue
            if d.measured:
                measured += 1
                t0 = sent_at.pop((d.plant_id, d.k), None)
                if t0 is not None:
                    latencies.append(now - t0)
                    in_period += now - t0 < NT
            else:
                estimated += 1

    for k in range(n_periods):
        for i in order:
            due = start + (k + phases[i]) * NT
            while True:
                rem = due - time.monotonic()
                if rem <= 0:
                    break
                for r in select.select(socks, [], [], rem)[0]:
                    drain(r)
            late_send = max(late_send, -rem)
            if rem < -0.001 and seq % 16 == 0:
                for r in socks:  # behind schedule: still read the answers, or their
                    drain(r)  # latency grows
            d = Datagram.measurement(
                plant_id=plant_ids[i],
                session=session,
                seq=seq,
                k=k,
                sent_at=time.monotonic(),
                y=0.01,
                x=(0.01, 0.0) if sensing == "state" else (),
                u_last=0.0,
                applied=() if sensing == "state" else ((0, 0.1), (40, 0.2), (100, 0.3)),
                fingerprint=fingerprint,
            )
            seq += 1
            try:
                socks[i % n_socks].send(encode(d, key))
                sent += 1
                sent_at[(plant_ids[i], k)] = d.sent_at
            except BlockingIOError:
                pass
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        for r in select.select(socks, [], [], 0.05)[0]:
            drain(r)
    out.put(
        {
            "sent": sent,
            "measured": measured,
            "estimated": estimated,
            "in_period": in_period,
            "latencies": latencies,
            "max_send_late_ms": late_send * 1e3,
        }
    )


def cpu_seconds(pid: int) -> tuple[float, float]:
    """User and system CPU time of ``pid`` and its live descendants (``/proc``), seconds."""
    tick = os.sysconf("SC_CLK_TCK")
    user = system = 0.0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            user += int(fields[11]) / tick
            system += int(fields[12]) / tick
            for task in Path(f"/proc/{p}/task").iterdir():
                kids = (task / "children").read_text().split()
                todo.extend(int(c) for c in kids)
        except (FileNotFoundError, ProcessLookupError):
            continue
    return user, system


def scenario_text(sensing: str) -> str:
    """The ``experiment`` scenario's text with ``[sensor] measures = sensing``."""
    text = (resources.files("dualrate.scenarios") / "experiment.toml").read_text()
    return text.replace('measures = "output"', f'measures = "{sensing}"', 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=2000)
    ap.add_argument("--senders", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--NT", type=float, default=0.2)
    ap.add_argument("--rt-priority", type=int, default=0)
    ap.add_argument("--sensing", choices=("state", "output"), default="state")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--sockets", type=int, default=16, help="source ports per sender")
    ap.add_argument(
        "--batch-window",
        type=float,
        default=None,
        help="the remote's --batch-window, wall ms (default: not passed, the remote's auto)",
    )
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="dualrate-capacity-"))
    key_file = tmp / "link.key"
    write_key(key_file)
    scenario = str(tmp / "scenario.toml")
    Path(scenario).write_text(scenario_text(args.sensing))
    stats = tmp / "remote.json"
    fingerprint = Fingerprint.of(load_scenario(scenario).system(), get("di-p")).digest
    remote = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dualrate.cli",
            "remote",
            "--scenario",
            scenario,
            "--strategy",
            "di-p",
            "--listen",
            "127.0.0.1:0",
            "--key-file",
            str(key_file),
            "--stats",
            str(stats),
            "--rt-priority",
            str(args.rt_priority),
            "--max-wall",
            str(args.seconds + 120),
            *(("--workers", str(args.workers)) if args.workers != 1 else ()),
            *(("--batch-window", str(args.batch_window)) if args.batch_window is not None else ()),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert remote.stdout is not None
        line = remote.stdout.readline()
        host, port = line.split("listening on ")[1].split()[0].split(":")
        addr = (host, int(port))
        ids = list(range(1, args.plants + 1))
        groups = [ids[i :: args.senders] for i in range(args.senders)]
        q: mp.Queue = mp.Queue()
        start = time.monotonic() + 1.0
        procs = [
            mp.Process(
                target=sender,
                args=(i, g, addr, str(key_file), args.NT, args.seconds, start, q, args.rt_priority)
                + (args.sensing, args.sockets, fingerprint),
            )
            for i, g in enumerate(groups)
        ]
        for p in procs:
            p.start()
        time.sleep(max(0.0, start - time.monotonic()))
        cpu0 = cpu_seconds(remote.pid)
        time.sleep(max(0.0, start + int(args.seconds / args.NT) * args.NT - time.monotonic()))
        cpu1 = cpu_seconds(remote.pid)
        res = [q.get(timeout=args.seconds + 60) for _ in procs]
        for p in procs:
            p.join(10)
    finally:
        remote.terminate()
        remote.wait(10)
    st = json.loads(stats.read_text())
    sent = sum(r["sent"] for r in res)
    measured = sum(r["measured"] for r in res)
    estimated = sum(r["estimated"] for r in res)
    dur = int(args.seconds / args.NT) * args.NT
    target = args.plants / args.NT
    pk = st["packets"]
    print(
        f"plants {args.plants} at NT = {args.NT:g} s over {dur:g} s, {args.senders} senders, "
        f"{args.sensing} sensing"
    )
    print(f"target rate             {target:10.0f} packets/s in and out")
    print(f"measurements sent       {sent:10d}  ({sent / dur:8.0f}/s)")
    print(f"remote received         {pk['recv_lr']:10d}  ({pk['recv_lr'] / dur:8.0f}/s)")
    print(f"answers at once (meas.) {measured:10d}  ({measured / dur:8.0f}/s)")
    print(f"estimated (timeouts)    {estimated:10d}  (no timely measurement; incl. after the end)")
    stale = pk["stale_lr"]
    print(f"lost before the remote  {sent - pk['recv_lr']:10d}  (sent, never read by the remote)")
    print(f"stale (after tau^lr_max){stale:10d}  (sent late by a sender; answered by estimate)")
    unanswered = pk["recv_lr"] - stale - measured
    print(f"read in time, unanswered{unanswered:10d}  ({unanswered / max(sent, 1):.4%})")
    print(
        f"remote compute per packet ms: p50 {st['compute_ms']['p50']}, "
        f"p99 {st['compute_ms']['p99']}, max {st['compute_ms']['max']}"
    )
    in_period = sum(r["in_period"] for r in res)
    lat = sorted(v for r in res for v in r["latencies"])
    p50 = lat[len(lat) // 2] * 1e3 if lat else float("nan")
    p99 = lat[int(0.99 * (len(lat) - 1))] * 1e3 if lat else float("nan")
    print(f"answered within NT      {in_period:10d}  ({in_period / max(sent, 1):.4%} of sent)")
    print(f"answer latency ms: p50 {p50:.3f}, p99 {p99:.3f}")
    user, system = cpu1[0] - cpu0[0], cpu1[1] - cpu0[1]
    cpu = user + system
    print(
        f"remote CPU over the load {cpu:8.3f} s: {cpu / max(measured, 1) * 1e6:.2f} us per "
        f"answered measurement, {cpu / max(pk['recv_lr'], 1) * 1e6:.2f} us per datagram read "
        f"({cpu / dur:.1%} of one core), load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"  of which user {user / max(measured, 1) * 1e6:.2f} us, system (the kernel's: "
        f"the sockets) {system / max(measured, 1) * 1e6:.2f} us per answered measurement"
    )
    if "batches" in st:
        b = st["batches"]
        windowed = (
            f", {b['windowed']} after a {b['window_ms']} ms window" if "windowed" in b else ""
        )
        print(f"remote batches          {b['n']:10d}  (mean {b['mean']} datagrams{windowed})")
    for w in st.get("workers", []):
        print(
            f"  worker pid {w['pid']}: recv_lr {w['packets']['recv_lr']}, "
            f"sent_rl {w['packets']['sent_rl']}, cpu {w['cpu_s']} s"
        )
    print(f"sender max lateness ms: {max(r['max_send_late_ms'] for r in res):.2f}")
    print(f"achieved / target rate: {measured / dur / target:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
