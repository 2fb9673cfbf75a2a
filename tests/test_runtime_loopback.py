"""The socket adapters over real UDP on loopback, and the commands' errors.

The sessions' logic is tested in memory (``test_runtime_sessions.py``); here the adapters
run on the wall clock, at time scale 0.25 (4 s of scenario time last 1 s), and the
assertions compare what the runs' own logs and stats count, so that they hold on a busy
machine. The bad-input cases run the command in-process (one line, exit 2).
"""

from __future__ import annotations

import json
import math
import os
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

import rt
from dualrate.cli import main
from dualrate.network.realisation import Realisation
from dualrate.runtime.blackchannel import new_session
from dualrate.runtime.clock import ScaledClock
from dualrate.runtime.experiment import relay_lr_lost
from dualrate.runtime.local import LocalNode
from dualrate.runtime.local_session import LocalSession
from dualrate.runtime.netaddr import free_port
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.runtime.realtime import rt_priority_available
from dualrate.runtime.remote import RemoteServer
from dualrate.runtime.remote_session import RemoteSession
from dualrate.scenarios import load_scenario
from dualrate.simulate import simulate
from dualrate.strategies import get

SCALE = rt.SCALE
PARITY_SCALE = 0.5


def sources_explained(st: dict, log: list[dict], wait_dd: float | None = None) -> None:
    """Every period that is not ``actual`` had no control packet in time, and the counts of
    the log and the stats agree: packets taken = accepted = periods with a packet."""
    for r in log:
        in_time = not r["rl_lost"] and (wait_dd is None or r["tau"] < wait_dd)
        assert (r["source"] == "actual") == in_time, r
    lost = sum(1 for r in log if r["rl_lost"])
    assert st["rl_lost"] == lost and st["periods"] == len(log)
    assert st["accepted"] == st["packets"]["recv_rl"] == st["packets"]["applied_rl"]
    assert st["accepted"] == len(log) - lost
    assert st["received"] == st["accepted"] + sum(st["rejected"].values())


@rt.realtime
def test_adapters_over_real_sockets() -> None:
    """Remote (a thread) and local (this thread) in one process; DD-P, so that the DD
    waiting time is an event too. Under load a packet may come late or after the waiting
    time: each such period is accounted for by the local's log and stats."""
    sc = load_scenario("experiment")
    strat = get("dd-p")
    key = os.urandom(32)
    rsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rsock.bind(("127.0.0.1", 0))
    remote = RemoteSession(
        sc.system(),
        strat,
        key,
        wait_lr=0.08,
        session_id=new_session(),
        time_scale=SCALE,
    )
    server = RemoteServer(remote, rsock)
    done = threading.Event()
    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)  # two loops in one process: hand the GIL over quickly
    th = threading.Thread(target=server.run, args=(done.is_set, 60.0))
    th.start()
    lsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lsock.connect(rsock.getsockname())
    plant = SimulatedPlant(sc.plant())
    local = LocalSession(
        sc.system(),
        strat,
        key,
        duration=4.0,
        session_id=new_session(),
        plant_id=3,
        rest=plant.read(0.0),
    )
    try:
        report = LocalNode(local, plant, lsock, ScaledClock(SCALE)).run()
        key_of = f"3:{local.session_id}"
        rt.wait_for(lambda: remote.stats()["plants"][key_of]["recv_lr"] == 20)
    finally:
        done.set()
        th.join(10)
        sys.setswitchinterval(old_switch)
        lsock.close()
        rsock.close()
    st = report.stats
    assert st["periods"] == 20 and st["packets"]["sent_lr"] == 20
    log = [vars(r) for r in report.records]
    sources_explained(st, log, wait_dd=sc.config.wait_dd)
    assert set(st["rejected"]) <= {"late", "early"}
    rs = server.stats()
    # at the remote each measurement was answered, in time or (late) by its estimate
    assert rs["applied"]["actual"] + rs["packets"]["stale_lr"] == 20
    assert rs["accepted"] == rs["applied"]["actual"] and rs["received"] == 20
    assert max(abs(r.y) for r in report.records) > 0.01  # the loop is closed
    print(f"real sockets: lateness {st['lateness_ms']}, sources {st['sources']}")


def constant_delay_scenario(tmp_path: Path) -> Path:
    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text()
    old = 'law = "shifted-exponential"  # (2.2)\neta = 0.04\nphi = 0.01\nmax = 0.08'
    assert old in text
    path = tmp_path / "constant.toml"
    path.write_text(text.replace(old, 'law = "constant"\nvalue = 0.04'))
    return path


@rt.realtime
def test_parity_of_the_commands_with_simulate_replaying_the_trace(tmp_path: Path) -> None:
    """``remote``, ``relay`` (a constant delay, its seeded losses) and ``local`` as processes,
    DI-P, against ``simulate`` replaying the run's own trace (lr losses from the relay's log).

    The sessions agree with the simulator to round-off (``test_runtime_sessions.py``); here
    the difference comes from the wall clock only: each scheduled actuation (and sample) is
    late by its lateness, and the replay rounds tau to the basic period. It is first order
    in the lateness, so the bar is 1 % of the reference step (0.05 m) per millisecond of the
    run's worst lateness in scenario time, and never below 1 %. Wall jitter counts 1/scale
    times in scenario time, so this test runs at time scale 0.5, with SCHED_FIFO if allowed.
    """
    scenario = constant_delay_scenario(tmp_path)
    duration = 6.0
    common = ["--scenario", str(scenario), "--time-scale", str(PARITY_SCALE)]
    prio = ["--rt-priority", str(rt_priority_available())]
    port = free_port()  # the remote's, so that remote and relay start together
    with rt.Processes() as procs:
        remote = procs.start(
            ["remote", "--strategy", "di-p", "--listen", f"127.0.0.1:{port}", "--insecure"]
            + common
            + prio
        )
        relay = procs.start(
            ["relay", "--listen", "127.0.0.1:0", "--to", f"127.0.0.1:{port}", "--seed", "4"]
            + ["--log", str(tmp_path / "relay.jsonl"), *common]
        )
        rt.address(remote)
        laddr = rt.address(relay)
        args = rt.local_args(tmp_path, laddr, duration, scale=PARITY_SCALE)
        fine = ["--fine-log", str(tmp_path / "f.csv")]
        res = rt.run([*args, "--scenario", str(scenario), *prio, *fine])
        codes = [rt.stop(relay), rt.stop(remote)]
    assert codes == [0, 0], "relay and remote exit 0 on SIGTERM"
    assert res.returncode == 0, res.stderr
    trace = Realisation.read_csv(tmp_path / "l.trace.csv")
    lr = relay_lr_lost(tmp_path / "relay.jsonl")
    lr_lost = np.array([lr.get(k, False) for k in range(len(trace))])
    assert trace.rl_lost.any() and lr_lost.any(), "the seed should lose packets both ways"
    from dualrate.commands.simulate import load_trace

    sc = load_scenario(str(scenario))
    tm = sc.config.timing
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    Realisation(lr_lost, trace.rl_lost, trace.tau).write_csv(tmp_path / "merged.csv")
    replay = load_trace(str(tmp_path / "merged.csv"), sc, n_periods)
    sim = simulate(sc.system(), "di-p", replay, duration=duration)
    y_rt = np.loadtxt(tmp_path / "f.csv", delimiter=",", skiprows=1)[:, 2]
    assert len(y_rt) == len(sim.y)
    err = float(np.max(np.abs(y_rt - sim.y)))
    worst_ms = json.loads((tmp_path / "l.json").read_text())["lateness_ms"]["max"] / PARITY_SCALE
    bar = 0.01 * 0.05 * max(1.0, worst_ms)
    print(f"parity: max |y_runtime - y_simulate| = {err:.3g} m (worst lateness {worst_ms:.3g} ms)")
    assert err <= bar, f"max |y_runtime - y_simulate| = {err:.3g} m > {bar:.3g} m"


def test_remote_port_in_use_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert main(["remote", "--listen", f"127.0.0.1:{port}", "--insecure"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already in use" in err


@pytest.mark.parametrize("addr", ["nonsense", "127.0.0.1", "127.0.0.1:99999"])
def test_local_bad_address_is_one_line_and_exit_2(
    tmp_path: Path, addr: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(rt.local_args(tmp_path, addr, 1.0)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--remote: address" in err


def test_missing_key_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["remote", "--listen", "127.0.0.1:0", "--key-file", str(tmp_path / "nope")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--key-file" in err


@rt.realtime
def test_absent_remote_runs_on_fallback_and_exits_2(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = rt.run(rt.local_args(tmp_path, f"127.0.0.1:{port}", 2.0))
    assert res.returncode == 2
    lines = res.stderr.splitlines()
    assert "--remote: address" in lines[-1] and "fallback" in lines[-1]
    assert "NOT authenticated" in lines[0]
    # the change of state is logged with k and the mode: H = 3 periods on the estimates
    assert "k=3 " in lines[1] and "fallback 'hold'" in lines[1] and len(lines) == 3
    st = json.loads((tmp_path / "l.json").read_text())
    assert st["periods"] == 10 and st["packets"]["recv_rl"] == 0
    assert st["packets"]["refused_icmp"] > 0
    assert st["sources"] == {"predicted": 3, "fallback": 7}


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@rt.realtime
def test_experiment_ctrl_c_leaves_no_orphans(tmp_path: Path) -> None:
    p = rt.start(
        [
            "experiment",
            "--strategy",
            "di-p",
            "--duration",
            "20",
            "--time-scale",
            str(SCALE),
            "--out",
            str(tmp_path / "exp"),
        ]
    )
    seen: set[int] = set()
    end = time.monotonic() + 60
    while time.monotonic() < end and len(seen) < 3:
        seen.update(rt.children_of(p.pid))
        time.sleep(0.1)
    assert len(seen) >= 3, "remote, relay and local should all have started"
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        raise
    assert p.returncode == 130, err[-2000:]
    assert [c for c in seen if _alive(c)] == []  # the experiment waited for each child
