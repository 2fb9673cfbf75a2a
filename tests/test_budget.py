"""Bounded work: a Monte Carlo or a sweep whose results would not fit in memory is refused
before it starts, with the estimate; a long one tells its ETA from its first chunk."""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import pytest

from dualrate.cli import main
from dualrate.errors import InputError
from dualrate.scenarios import load_scenario
from dualrate.simulate.budget import RunCost, check_memory, result_bytes, simulated
from dualrate.simulate.montecarlo import simulate_runs

HUGE = str(10**12)


@pytest.mark.parametrize(
    "argv",
    [
        ["montecarlo", "--runs", HUGE],
        ["sweep", "--grid", "p=0.1:0.5:3", "--runs", HUGE],
    ],
    ids=lambda argv: argv[0],
)
def test_a_huge_number_of_runs_is_refused_quickly_without_allocating(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tracemalloc.start()
    t0 = time.monotonic()
    code = main([*argv, "--out", str(tmp_path / "out")])
    wall = time.monotonic() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and wall < 5.0
    assert peak < 50e6  # bytes: nothing of the TBs the runs would need
    assert len(err) == 1 and "--runs: runs: 10^12 runs" in err[0] and "available" in err[0]
    assert not (tmp_path / "out").exists()  # refused before anything was written


@pytest.mark.parametrize("strategies", [["di-p"], ["dd-np", "dd-p", "di-p"]])
def test_the_estimate_is_the_arrays_a_batch_keeps_per_run(strategies: list[str]) -> None:
    sc = load_scenario("paper")
    runs = 24
    res = simulate_runs(sc.system(), sc.network, strategies, runs=runs, duration=1.0, seed=3)
    kept = sum(
        a.nbytes for m in ("E", "O", "J1", "J2", "ymax", "ymin") for a in getattr(res, m).values()
    )
    assert sorted(res.E) == sorted(simulated(strategies))
    assert result_bytes(runs, strategies) == kept + runs * 3 * 8  # + the summary's copies


def test_runs_that_fit_are_not_refused() -> None:
    need = result_bytes(1000, ["di-p"])
    assert check_memory(1000, ["di-p"], available=need) == need
    with pytest.raises(InputError, match="at most 999 runs fit"):
        check_memory(1000, ["di-p"], available=need - 1)


def test_the_eta_counts_whole_chunks_per_process() -> None:
    cost = RunCost(fixed=1.0, per_run=0.01)
    assert cost.eta(runs=250, chunk=100, workers=1) == 3 * (1.0 + 1.0)
    assert cost.eta(runs=250, chunk=100, workers=3) == 1.0 + 1.0
    assert cost.eta(runs=50, chunk=100, workers=2) == 1.0 + 0.5


ETA_PROBE = """
import sys
import dualrate.commands.montecarlo as mc
from dualrate.cli import main
mc.ETA_FROM = 10
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("workers", ["1", "2"])
def test_the_eta_is_told_once_from_the_first_chunk(tmp_path: Path, workers: str) -> None:
    """In this process or, with workers, by the worker of the first chunk (its stderr).

    In a process of its own: a worker writes to the stderr of the fork server, which is
    that of the process when it started the server; in this test process, an earlier
    test's captured one."""
    import subprocess
    import sys

    argv = ["montecarlo", "--runs", "20", "--duration", "3", "--chunk", "10"]
    argv += ["--workers", workers, "--out", str(tmp_path)]
    proc = subprocess.run(
        [sys.executable, "-c", ETA_PROBE, *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    line = "dualrate montecarlo: 20 runs, results about 0.00432 MB; ETA about "
    assert proc.stderr.count(line) == 1, proc.stderr
    assert f"on {workers} process(es) (from the first chunk: " in proc.stderr


def test_the_first_chunk_eta_extrapolates_its_periods(monkeypatch: pytest.MonkeyPatch) -> None:
    """Period 1 ends at 0.3 s (0.1 s a period after 0.2 s of set-up), period 10 at 1.2 s:
    a chunk of 100 periods takes 100 * 0.1 s after the set-up, which a process pays once;
    3 chunks on 2 processes, 2 rounds: 0.2 + 2 * 10 s."""
    from dualrate.simulate import budget

    clock = iter([0.0, 0.3, 1.2])  # start, period 1, period 10: the clock is read there
    monkeypatch.setattr(budget.time, "perf_counter", lambda: next(clock))
    told: list[str] = []
    monkeypatch.setattr(budget, "print", lambda line, **kw: told.append(line), raising=False)
    eta = budget.FirstChunkEta("x", runs=250, n_periods=100, chunk=100, workers=2)
    eta.start()
    for _ in range(12):
        eta(1.0)
    assert told == [eta.line(fixed=0.2, per_period=0.1)]
    assert "ETA about 20 s on 2 process(es) (from the first chunk: 100 ms a run, 0.2 s" in told[0]


@pytest.mark.parametrize(
    ("cgroup", "files", "room"),
    [
        ("0::/job\n", {"job/memory.max": "1000\n", "job/memory.current": "300\n"}, 700),
        ("0::/job\n", {"job/memory.max": "max\n", "job/memory.current": "300\n"}, None),
        (
            "4:memory:/box\n0::/\n",
            {
                "memory/box/memory.limit_in_bytes": "5000",
                "memory/box/memory.usage_in_bytes": "4000",
            },
            1000,
        ),
        (
            "4:memory:/box\n",
            {
                "memory/box/memory.limit_in_bytes": "9223372036854771712",
                "memory/box/memory.usage_in_bytes": "4000",
            },
            None,
        ),
        ("0::/job\n", {"job/memory.max": "100\n", "job/memory.current": "300\n"}, 0),
        ("0::/gone\n", {}, None),
    ],
)
def test_the_memory_cgroup_limits_the_memory_available(
    tmp_path: Path, cgroup: str, files: dict[str, str], room: int | None
) -> None:
    """v2 and v1 limits, no limit, over the limit, no files."""
    from dualrate.simulate.budget import cgroup_room

    (tmp_path / "cgroup").write_text(cgroup)
    for name, text in files.items():
        f = tmp_path / "fs" / name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    assert cgroup_room(str(tmp_path / "cgroup"), str(tmp_path / "fs")) == room


def test_the_memory_check_refuses_what_the_cgroup_has_no_room_for(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from dualrate.simulate import budget

    monkeypatch.setattr(budget, "cgroup_room", lambda: 10_000)
    assert budget.available_memory() == 10_000
    with pytest.raises(InputError, match="more than the 10 kB available"):
        check_memory(1000, ["di-p"])
