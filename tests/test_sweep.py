"""``dualrate sweep``: grid parsing, local processes and a Dask LocalCluster."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from dualrate.cli import main
from dualrate.errors import InputError
from dualrate.scenarios import load_scenario
from dualrate.simulate.sweep import apply_point, parse_grid, run_point


def test_parse_grid_forms() -> None:
    g = parse_grid("p=0.1:0.5:5,M=1..3,q=0;10")
    assert g["p"] == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert g["M"] == [1, 2, 3]
    assert g["q"] == [0.0, 10.0]


@pytest.mark.parametrize(
    "bad", ["x=1", "p", "p=a:b:c", "M=1.5..3", "p=0.1:0.2", "M=0.5", "p=1,p=2"]
)
def test_parse_grid_rejects(bad: str) -> None:
    with pytest.raises(InputError):
        parse_grid(bad)


def test_a_grid_point_is_the_scenario_variant() -> None:
    sc = load_scenario("paper")
    point = {"p": 0.1, "M": 2, "N": 3, "q": 10.0, "eta": 0.03}
    assert apply_point(sc, point) == sc.variant(**point)


def test_a_bad_grid_value_names_the_grid_and_the_parameter() -> None:
    with pytest.raises(InputError) as err:
        apply_point(load_scenario("paper"), {"p": 1.5})
    assert (err.value.file, err.value.field) == ("--grid", "p")


def test_point_statistics_depend_on_the_point() -> None:
    lo = run_point("paper", {"p": 0.1}, ["di-p"], 20, 6.0, 1)
    hi = run_point("paper", {"p": 0.5}, ["di-p"], 20, 6.0, 1)
    assert lo["dd-np.E.mean"] < hi["dd-np.E.mean"]  # more losses, worse DD-NP


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


ARGS = ["--grid", "p=0.1:0.3:2,M=1..2", "--strategy", "di-p", "--runs", "8", "--duration", "3"]


def test_local_sweep_writes_table_and_figure(tmp_path: Path) -> None:
    assert main(["sweep", *ARGS, "--workers", "2", "--out", str(tmp_path)]) == 0
    rows = _read(tmp_path / "sweep.csv")
    assert [(r["p"], r["M"]) for r in rows] == [
        ("0.1", "1"),
        ("0.1", "2"),
        ("0.3", "1"),
        ("0.3", "2"),
    ]
    assert all(float(r["di-p.J1.p50"]) <= 100 for r in rows)
    assert (tmp_path / "sweep.png").stat().st_size > 0


def test_dask_local_cluster_gives_the_same_table(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    a, b = tmp_path / "local", tmp_path / "dask"
    assert main(["sweep", *ARGS, "--workers", "1", "--out", str(a)]) == 0
    assert main(["sweep", *ARGS, "--workers", "1", "--dask", "local", "--out", str(b)]) == 0
    assert _read(a / "sweep.csv") == _read(b / "sweep.csv")


def test_bad_grid_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--grid", "zz=1", "--out", str(tmp_path)]) == 2
    assert "zz" in capsys.readouterr().err


def test_unreachable_dask_scheduler_exits_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr("dualrate.dask_tasks.CONNECT_TIMEOUT", "1s")  # 10 s by default
    argv = ["sweep", "--grid", "M=1", "--runs", "2", "--duration", "1"]
    assert main([*argv, "--dask", "tcp://127.0.0.1:9", "--out", str(tmp_path)]) == 2
