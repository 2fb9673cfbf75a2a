"""Crash-safe outputs of the local side: written as the run goes, whole after a SIGKILL.

The journal's files are compared with what the local wrote at its end before the journal
(the log through the csv module, the trace through ``Realisation.write_csv``, the fine log
rebuilt from the plant's events by ``trajectory``); the processes are killed mid-run.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

import rt
from dualrate.runtime.impairment import Impairer, link_impairments
from dualrate.runtime.journal import LocalJournal
from dualrate.runtime.local_session import LocalSession
from dualrate.runtime.plant_io import SimulatedPlant, trajectory
from dualrate.runtime.records import LOG_COLUMNS, LocalReport
from dualrate.scenarios import Scenario, load_scenario
from inmemory import Link, local_session, remote_session

# -- the files at a normal end: the same bytes as the writers at the end gave ----------------


def old_log(path: Path, report: LocalReport) -> None:
    """The log as ``LocalReport.write_log`` wrote it at the end (csv module; LF now)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(LOG_COLUMNS)
        for r in report.records:
            lr = "" if r.lr_lost is None else int(r.lr_lost)
            tau = "" if math.isnan(r.tau) else f"{r.tau:.6f}"
            cells = [r.k, f"{r.t:.6f}", f"{r.r:.9g}", f"{r.y:.9g}", r.source, tau, lr]
            w.writerow([*cells, int(r.rl_lost)])


def old_fine_log(path: Path, sc: Scenario, report: LocalReport, duration: float) -> None:
    """The fine log as ``commands/local.py`` rebuilt it at the end from the plant's events."""
    tm = sc.config.timing
    n = min(tm.steps(duration), len(report.records) * tm.steps_per_period)
    t = np.arange(n, dtype=np.float64) * tm.t
    y, u = trajectory(sc.plant(), report.events, t)
    r = np.array([sc.reference(float(v)) for v in t])
    with open(path, "w") as f:
        f.write("t,r,y,u\n")
        for row in zip(t, r, y, u, strict=True):
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")


@pytest.mark.parametrize("strategy", ["di-p", "dd-p"])
def test_the_journal_writes_the_bytes_the_writers_at_the_end_wrote(
    tmp_path: Path, strategy: str
) -> None:
    sc = load_scenario("experiment")
    duration = 6.05  # ends inside a period: the last period's fine rows stop at the duration
    local, plant = local_session(sc, strategy, duration=duration)
    imps = link_impairments(sc)
    link = Link(
        local,
        remote_session(sc, strategy),
        plant,
        lr=Impairer(imps["lr"], "lr", 7),
        rl=Impairer(imps["rl"], "rl", 7),
    )
    stats_of = lambda: {"periods": len(local.records)}  # noqa: E731
    journal = _journal(tmp_path, sc, local, plant, duration, stats_of=stats_of)
    NT = sc.config.timing.NT
    for k in range(1, local.periods + 1):  # the adapter's waits: one period at a time
        link.run(until=k * NT - 1e-6)
        while journal.idle(1.0, False):
            pass
    report = link.run()
    journal.close(complete=True, reason="finished")
    assert report.realisation().rl_lost.any(), "the seed should lose control packets"
    old_log(tmp_path / "old-log.csv", report)
    unknown = np.array([r.lr_lost is None for r in report.records], dtype=bool)
    report.realisation().write_csv(tmp_path / "old-trace.csv", unknown_lr=unknown)
    old_fine_log(tmp_path / "old-fine.csv", sc, report, duration)
    for name in ("log", "trace", "fine"):
        new, old = tmp_path / f"{name}.csv", tmp_path / f"old-{name}.csv"
        assert new.read_bytes() == old.read_bytes(), name
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats == {"periods": local.periods, "complete": True, "reason": "finished"}


def _journal(
    tmp: Path,
    sc: Scenario,
    local: LocalSession,
    plant: SimulatedPlant,
    duration: float,
    stats_of: Callable[[], dict[str, Any]] = dict,
    **options: Any,
) -> LocalJournal:
    """The journal of an in-memory run: ``log.csv``, ``trace.csv``, ``stats.json`` and
    ``fine.csv`` in ``tmp``; ``options`` are the journal's keywords (``clock``, ``cpu``)."""
    return LocalJournal(
        *(tmp / "log.csv", tmp / "trace.csv", tmp / "stats.json", stats_of),
        local.records,
        plant.events,
        fine=tmp / "fine.csv",
        plant=sc.plant(),
        reference=sc.reference,
        timing=sc.config.timing,
        steps=sc.config.timing.steps(duration),
        **options,
    )


def test_the_journal_writes_the_rows_at_once_and_the_fine_rows_in_a_long_wait(
    tmp_path: Path,
) -> None:
    sc = load_scenario("experiment")
    local, plant = local_session(sc, duration=2.0)
    link = Link(local, remote_session(sc), plant)
    journal = _journal(tmp_path, sc, local, plant, 2.0)
    link.run(until=sc.config.timing.NT + 1e-6)  # period 0 closed, 1 begun
    assert journal.idle(0.001, True) and len(_rows(tmp_path / "log.csv")) == 1
    assert not journal.idle(1.0, True)  # the packet of period 1 is awaited
    assert not journal.idle(0.001, False)  # too short a wait for the fine rows
    assert journal.idle(1.0, False) and journal.pending == 0
    link.run(until=3 * sc.config.timing.NT + 1e-6)  # periods 1, 2 closed, 3 begun
    assert journal.idle(0.001, True)  # the rows
    assert not journal.idle(0.001, True)  # two periods behind, but too short a wait
    assert journal.idle(1.0, True)  # two behind: the fine rows without the packet
    assert journal.pending == 1 and not journal.idle(1.0, True)
    journal.close(complete=False, reason="interrupted (SIGTERM)")
    assert len(_rows(tmp_path / "fine.csv")) == 3 * sc.config.timing.steps_per_period


def test_fine_rows_that_take_over_a_quarter_of_every_wait_are_written_one_period_behind(
    tmp_path: Path,
) -> None:
    """Each period's fine rows cost 8 ms of CPU and no wait is longer than 20 ms (a 25 ms fast
    period): never 4 times their time, so with one period behind they wait; once two are
    behind they go out in a 20 ms wait (8 ms and the 5 ms margin). The fine log stays one
    or two periods behind the log, not stalled to the end of the run (the local's own rows
    take 5 ms a period)."""
    sc = load_scenario("experiment")
    local, plant = local_session(sc, duration=4.0)
    link = Link(local, remote_session(sc), plant)
    cpu = [0.0]

    def costly() -> float:  # read before and after each write: 8 ms a write
        cpu[0] += 0.008
        return cpu[0]

    journal = _journal(tmp_path, sc, local, plant, 4.0, cpu=costly)
    NT = sc.config.timing.NT
    for k in range(1, local.periods):
        link.run(until=k * NT + 1e-6)  # period k - 1 closed
        while journal.idle(0.02, False):
            pass
        # the first write, before its time is known, goes out at once; then one behind
        assert journal.pending == (0 if k == 1 else 1), (k, journal.pending)
    spp = sc.config.timing.steps_per_period
    assert len(_rows(tmp_path / "fine.csv")) >= (local.periods - 3) * spp
    journal.close(complete=False, reason="interrupted (SIGTERM)")


def test_the_journal_times_the_fine_rows_on_cpu_so_a_preempted_write_does_not_stall_them(
    tmp_path: Path,
) -> None:
    """A loaded machine: every write is preempted for 250 ms of wall time (the wall clock
    jumps in it), but costs its real CPU time (a few ms for a period's fine rows). The fine
    rows still go out in the next 50 ms waits, and the stats are on disk, ``running``, from
    the journal's opening. Timed on the wall clock, the first write would have made the rows
    wait for a 1 s wait, which no fast period of this scenario gives, to the end of the run."""
    sc = load_scenario("experiment")
    local, plant = local_session(sc, duration=4.0)
    link = Link(local, remote_session(sc), plant)
    wall = [0.0]

    def preempted() -> float:
        wall[0] += 0.25
        return wall[0]

    stats_of = lambda: {"periods": len(local.records)}  # noqa: E731
    journal = _journal(tmp_path, sc, local, plant, 4.0, stats_of=stats_of, clock=preempted)
    rt.wait_for(lambda: (tmp_path / "stats.json").exists(), 10)  # the helper thread writes it
    assert json.loads((tmp_path / "stats.json").read_text()) == {
        "periods": 0, "complete": False, "reason": "running"
    }  # fmt: skip
    NT = sc.config.timing.NT
    for k in range(1, local.periods):
        link.run(until=k * NT + 1e-6)  # period k - 1 closed
        assert journal.idle(0.05, False)  # the rows
        assert journal.idle(0.05, False) and journal.pending == 0, k  # the fine rows
    spp = sc.config.timing.steps_per_period
    assert len(_rows(tmp_path / "fine.csv")) == (local.periods - 1) * spp
    journal.close(complete=False, reason="interrupted (SIGTERM)")


# -- the processes, killed ---------------------------------------------------------------------


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@rt.realtime
def test_a_local_killed_mid_run_leaves_every_period_but_the_last_two(tmp_path: Path) -> None:
    """SIGKILL after some periods: every period the remote saw begin, but the last two, is on
    disk, each row complete. The local is frozen (SIGSTOP) first, so that the remote's count
    of its measurements is the number of periods begun, whatever the load. The fine log
    holds whole periods from the first on, none the log has not: how far it lags depends on
    the waits the local had for it (1-2 periods on a quiet machine; 8 behind of 13 once, with
    two busy loops and another real-time test beside it)."""
    sc = load_scenario("experiment")
    args = [*rt.local_args(tmp_path, "", 60.0), "--fine-log", str(tmp_path / "l.fine.csv")]
    with rt.remote_thread(None) as (server, _, addr):
        args[args.index("--remote") + 1] = f"{addr[0]}:{addr[1]}"
        with rt.Processes() as procs:
            p = procs.start(args)
            stats_file = tmp_path / "l.json"
            rt.wait_for(lambda: stats_file.exists() and len(_rows(tmp_path / "l.csv")) >= 12)
            p.send_signal(signal.SIGSTOP)
            time.sleep(0.5)  # the last measurement reaches the remote
            begun = max(st.recv_lr for st in list(server.session.plants.values()))
            p.kill()
            p.wait(10)
    stats = json.loads(stats_file.read_text())
    assert (stats["complete"], stats["reason"]) == (False, "running")
    log, trace = _rows(tmp_path / "l.csv"), _rows(tmp_path / "l.trace.csv")
    n = len(log)
    assert begun - 2 <= n <= begun - 1  # the current period is not closed
    assert [int(r["k"]) for r in log] == list(range(n))
    assert [int(r["k"]) for r in trace] == list(range(n))
    for row in log:
        assert None not in row.values() and row["source"] in ("actual", "predicted", "fallback")
        float(row["t"]), float(row["y"])
    fine = np.loadtxt(tmp_path / "l.fine.csv", delimiter=",", skiprows=1, ndmin=2)
    spp = sc.config.timing.steps_per_period
    assert fine.shape[1] == 4 and fine.shape[0] % spp == 0
    assert fine.shape[0] // spp <= n
    t = sc.config.timing.t
    assert_allclose(fine[:, 0], t * np.arange(fine.shape[0]), rtol=0, atol=1e-6)  # 9 digits
    print(f"fine log: {fine.shape[0] // spp} periods of the log's {n}")


@rt.realtime
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_local_stopped_by_a_signal_says_so_in_its_stats(
    tmp_path: Path, sig: signal.Signals
) -> None:
    with rt.remote_thread(None) as (server, _, addr):
        p = rt.start(rt.local_args(tmp_path, f"{addr[0]}:{addr[1]}", 60.0))
        try:
            rt.wait_for(lambda: rt.answered(server, 5))
            p.send_signal(sig)
            assert p.wait(20) == 0
        finally:
            p.kill()
            p.wait(5)
            for f in (p.stdout, p.stderr):
                if f is not None:
                    f.close()
    stats = json.loads((tmp_path / "l.json").read_text())
    assert (stats["complete"], stats["reason"]) == (False, f"interrupted ({sig.name})")
    assert len(_rows(tmp_path / "l.csv")) == stats["periods"]


@rt.realtime
def test_a_local_that_ends_as_planned_says_complete(tmp_path: Path) -> None:
    with rt.remote_thread(None) as (_, _, addr):
        r = rt.run(rt.local_args(tmp_path, f"{addr[0]}:{addr[1]}", 2.0))
    assert r.returncode == 0, r.stderr
    stats = json.loads((tmp_path / "l.json").read_text())
    assert (stats["complete"], stats["reason"]) == (True, "finished")
    assert len(_rows(tmp_path / "l.csv")) == stats["periods"] == 10


def interrupted_summary(out: Path, scenario: str, axes: tuple[str, ...]) -> dict[str, Any]:
    """``experiment --strategy di-p`` on ``scenario``, sent SIGTERM once its nominal run is
    complete on every axis (``()``: one axis) and DD-NP has begun; it exits 130 and its
    ``summary.json`` is returned."""
    args = ["experiment", "--scenario", scenario, "--strategy", "di-p", "--duration", "60"]
    folders = [out / "nominal" / a for a in axes] or [out / "nominal"]
    done = [f / "local.json" for f in folders]
    with rt.Processes() as procs:
        p = procs.start([*args, "--time-scale", "0.05", "--out", str(out), "--rt-priority", "0"])
        nominal = lambda: all(f.exists() and json.loads(f.read_text())["complete"]  # noqa: E731
                              for f in done)  # fmt: skip
        next_log = out / "dd-np" / (axes[0] if axes else "") / "log.csv"
        for cond, timeout in ((nominal, 120), (next_log.exists, 60)):  # the next run began
            rt.wait_for(lambda: cond() or p.poll() is not None, timeout)  # noqa: B023
            assert p.poll() is None, p.communicate()[1]
        p.send_signal(signal.SIGTERM)
        assert p.wait(60) == 130
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    assert (summary["complete"], summary["reason"]) == (False, "interrupted (SIGTERM)")
    assert summary["strategies"] == {}
    return summary


@rt.realtime
def test_an_experiment_interrupted_writes_the_summary_of_the_runs_that_finished(
    tmp_path: Path,
) -> None:
    summary = interrupted_summary(tmp_path / "exp", "experiment", ())
    assert summary["nominal"]["E"] == 0.0


@rt.realtime
def test_a_two_axis_experiment_interrupted_writes_the_summary_of_the_runs_that_finished(
    tmp_path: Path,
) -> None:
    summary = interrupted_summary(tmp_path / "exp", "lissajous", ("x", "y"))
    assert summary["axes"] == ["x", "y"]
    assert summary["nominal"]["x"]["E"] == summary["nominal"]["y"]["E"] == 0.0
    assert summary["nominal"]["path"]["E"] == 0.0


# -- remote and relay: no planned end, their stats say how they stopped ------------------------


@rt.realtime
def test_the_remote_and_the_relay_say_how_they_stopped(tmp_path: Path) -> None:
    remote = ["remote", "--listen", "127.0.0.1:0", "--insecure", "--max-wall", "1.5"]
    relay = ["relay", "--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--duration", "1.5"]
    for name, argv, reason in (
        ("remote", remote, "stopped (--max-wall)"),
        ("relay", relay, "stopped (--duration)"),
    ):
        r = rt.run([*argv, "--stats", str(tmp_path / f"{name}.json")], timeout=60)
        assert r.returncode == 0, r.stderr
        stats = json.loads((tmp_path / f"{name}.json").read_text())
        assert (stats["complete"], stats["reason"]) == (True, reason), name


def test_the_remote_runs_until_a_signal_by_default() -> None:
    from dualrate.cli import build_parser

    args = build_parser("remote").parse_args(["remote", "--listen", ":0", "--insecure"])
    assert args.max_wall is None
