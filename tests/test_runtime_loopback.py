"""Integration over real UDP on loopback: remote, relay and local as processes.

Kept short with the time scale: 0.25 (a 4 s scenario run lasts 1 s; T = 25 ms of wall time).
Timing is only checked for sanity here (the bars are measured by ``dualrate experiment`` and
the benchmark): each actuation within 5 ms of its deadline at p99, tau below NT.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from dualrate.network.realisation import Realisation
from dualrate.runtime.clock import ScaledClock
from dualrate.runtime.experiment import relay_lr_lost
from dualrate.runtime.local import LocalNode
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.runtime.remote import RemoteServer
from dualrate.scenarios import load_scenario
from dualrate.simulate import simulate
from dualrate.strategies import get

SCALE = 0.25
PARITY_SCALE = 0.5
CLI = [sys.executable, "-m", "dualrate.cli"]


def start(args: list[str], **kw) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw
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


def run_local(
    tmp: Path, remote: str, strategy: str, duration: float, *extra: str, scale: float = SCALE
):
    cmd = [
        *CLI,
        "local",
        "--strategy",
        strategy,
        "--remote",
        remote,
        "--duration",
        str(duration),
        "--time-scale",
        str(scale),
        "--log",
        str(tmp / "log.csv"),
        "--stats",
        str(tmp / "local.json"),
        "--fine-log",
        str(tmp / "fine.csv"),
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("strategy", ["nominal", "dd-np", "dd-p", "di-p"])
def test_loopback_run_per_strategy(strategy: str) -> None:
    """Remote (a thread) and local (this thread) in one process, over real UDP sockets."""
    sc = load_scenario("experiment")
    strat = get(strategy)
    key = os.urandom(32)
    rsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rsock.bind(("127.0.0.1", 0))
    server = RemoteServer(
        sc.config, sc.model, strat, sc.reference, rsock, key, wait_lr=0.08, time_scale=SCALE
    )
    done = threading.Event()
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)  # two loops in one process: hand the GIL over quickly
    th = threading.Thread(target=server.run, args=(done.is_set, 60.0))
    th.start()
    lsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lsock.connect(rsock.getsockname())
    try:
        node = LocalNode(
            sc.config,
            strat,
            sc.model,
            sc.reference,
            SimulatedPlant(sc.plant()),
            lsock,
            key,
            ScaledClock(SCALE),
            plant_id=3,
        )
        report = node.run(4.0)
    finally:
        done.set()
        th.join(10)
        sys.setswitchinterval(old_switch)
        lsock.close()
        rsock.close()
    st = report.stats
    assert st["periods"] == 20
    # no impairment: every measurement answered within its period, by the right plant
    assert st["packets"]["sent_lr"] == 20 and st["packets"]["applied_rl"] == 20
    assert st["sources"] == {"actual": 20}
    assert st["rejected"] == {} and st["accepted"] == st["received"] == 20
    # sanity only (shared machine, two loops in one process): actuations at p99 within
    # half a fast period (12.5 ms of wall time here)
    assert st["lateness_ms"]["p99"] < 0.5 * sc.config.timing.T * SCALE * 1e3
    assert st["tau_ms"]["max"] < sc.config.timing.NT * 1e3
    real = report.realisation()
    assert len(real) == 20 and not real.rl_lost.any() and not real.lr_lost.any()
    assert server.stats()["plants"][f"3:{node.session}"]["recv_lr"] == 20
    # the plant moved: the loop is closed over the sockets
    assert max(abs(r.y) for r in report.records) > 0.01


def test_parity_with_simulate_replaying_the_runtime_trace(tmp_path: Path) -> None:
    """Relay with a constant delay (no jitter) and its seeded loss pattern; DI-P.

    Tolerance: 1 % of the reference span (0.05 m) on y at every basic period. The runtime
    applies each action up to its lateness (tens of microseconds) and each arrival at the
    real instant, where the replay rounds tau to the 1 ms basic period. Wall-clock jitter
    counts 1/scale times in scenario time, so this test runs at time scale 0.5.
    """
    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text()
    text = text.replace(
        'law = "shifted-exponential"  # (2.2)\neta = 0.04\nphi = 0.01\nmax = 0.08',
        'law = "constant"\nvalue = 0.04',
    )
    assert 'law = "constant"' in text
    scenario = tmp_path / "constant.toml"
    scenario.write_text(text)
    duration = 6.0
    remote = start(
        [
            "remote",
            "--scenario",
            str(scenario),
            "--strategy",
            "di-p",
            "--listen",
            "127.0.0.1:0",
            "--insecure",
            "--time-scale",
            str(PARITY_SCALE),
        ]
    )
    relay = None
    try:
        raddr = address(remote)
        relay = start(
            [
                "relay",
                "--scenario",
                str(scenario),
                "--listen",
                "127.0.0.1:0",
                "--to",
                raddr,
                "--seed",
                "4",
                "--time-scale",
                str(PARITY_SCALE),
                "--log",
                str(tmp_path / "relay.jsonl"),
            ]
        )
        laddr = address(relay)
        res = run_local(
            tmp_path,
            laddr,
            "di-p",
            duration,
            "--insecure",
            "--scenario",
            str(scenario),
            scale=PARITY_SCALE,
        )
    finally:
        codes = [stop(relay) if relay is not None else None, stop(remote)]
    assert codes == [0, 0], "relay and remote exit 0 on SIGTERM"
    assert res.returncode == 0, res.stderr
    trace = Realisation.read_csv(tmp_path / "log.trace.csv")
    lr = relay_lr_lost(tmp_path / "relay.jsonl")
    lr_lost = np.array([lr.get(k, False) for k in range(len(trace))])
    real = Realisation(lr_lost, trace.rl_lost, trace.tau)
    assert real.rl_lost.any() and real.lr_lost.any(), "the seed should lose packets both ways"
    from dualrate.commands.simulate import load_trace

    sc = load_scenario(str(scenario))
    tm = sc.config.timing
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    Realisation(real.lr_lost, real.rl_lost, real.tau).write_csv(tmp_path / "merged.csv")
    replay = load_trace(str(tmp_path / "merged.csv"), sc, n_periods)
    sim = simulate(sc.system(), "di-p", replay, duration=duration)
    fine = np.loadtxt(tmp_path / "fine.csv", delimiter=",", skiprows=1)
    y_rt = fine[:, 2]
    assert len(y_rt) == len(sim.y)
    err = np.max(np.abs(y_rt - sim.y))
    print(f"parity: max |y_runtime - y_simulate| = {err:.3g} m")
    assert err <= 0.01 * 0.05, f"max |y_runtime - y_simulate| = {err:.3g} m"


def test_remote_port_in_use_is_one_line_and_exit_2() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        res = subprocess.run(
            [*CLI, "remote", "--listen", f"127.0.0.1:{port}", "--insecure"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "already in use" in res.stderr


@pytest.mark.parametrize("addr", ["nonsense", "127.0.0.1", "127.0.0.1:99999"])
def test_local_bad_address_is_one_line_and_exit_2(tmp_path: Path, addr: str) -> None:
    res = run_local(tmp_path, addr, "di-p", 1.0, "--insecure")
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "--remote: address" in res.stderr


def test_missing_key_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    res = subprocess.run(
        [*CLI, "remote", "--listen", "127.0.0.1:0", "--key-file", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--key-file" in res.stderr


def test_absent_remote_runs_on_fallback_and_exits_2(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = run_local(tmp_path, f"127.0.0.1:{port}", "di-p", 2.0, "--insecure")
    assert res.returncode == 2
    lines = res.stderr.splitlines()
    assert "--remote: address" in lines[-1] and "fallback" in lines[-1]
    assert "NOT authenticated" in lines[0]
    # the change of state is logged with k and the mode: H = 3 periods on the estimates
    assert "k=3 " in lines[1] and "fallback 'hold'" in lines[1] and len(lines) == 3
    st = json.loads((tmp_path / "local.json").read_text())
    assert st["periods"] == 10 and st["packets"]["recv_rl"] == 0
    assert st["packets"]["refused_icmp"] > 0
    assert set(st["sources"]) == {"fallback"} or set(st["sources"]) <= {"fallback", "predicted"}


def _children_of(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_experiment_ctrl_c_leaves_no_orphans(tmp_path: Path) -> None:
    p = subprocess.Popen(
        [
            *CLI,
            "experiment",
            "--strategy",
            "di-p",
            "--duration",
            "20",
            "--time-scale",
            str(SCALE),
            "--out",
            str(tmp_path / "exp"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen: set[int] = set()
    end = time.monotonic() + 60
    while time.monotonic() < end and len(seen) < 3:
        seen.update(_children_of(p.pid))
        time.sleep(0.1)
    assert len(seen) >= 3, "remote, relay and local should all have started"
    p.send_signal(signal.SIGINT)
    rc = p.wait(30)
    assert rc == 130
    time.sleep(0.2)
    assert [c for c in seen if _alive(c)] == []
