"""``dualrate experiment --scenario lissajous --plant-io opcua``: one twin is both axes' plant."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

import rt
from dualrate.cli import main


@rt.realtime
def test_the_two_axis_experiment_drives_one_twin_on_each_axis_s_nodes(tmp_path: Path) -> None:
    """Per run one twin serves both axes: its log has writes of ``x`` and of ``y``, each
    axis's output is rebuilt from its own rows (``fine.csv``), and each local drove and read
    its own axis: the positions it logged are nearer to its axis's rebuilt output than to
    the other axis's. The summary records ``plant_io: opcua`` and finite figures per axis."""
    out = tmp_path / "exp"
    res = rt.run(
        ["experiment", "--scenario", "lissajous", "--strategy", "di-p", "--plant-io", "opcua"]
        + ["--duration", "4", "--time-scale", "0.5", "--out", str(out)],
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant_io"] == "opcua" and summary["axes"] == ["x", "y"]
    for entry in [summary["nominal"], *summary["strategies"].values()]:
        for a in ("x", "y"):
            assert all(math.isfinite(entry[a][k]) for k in ("E", "O", "J1", "J2"))
    for name in ("nominal", "dd-np", "di-p"):
        with open(out / name / "twin.csv", newline="") as f:
            assert {r["axis"] for r in csv.DictReader(f)} == {"x", "y"}
        fine = {
            a: np.genfromtxt(out / name / a / "fine.csv", delimiter=",", names=True)
            for a in ("x", "y")
        }
        for a, b in (("x", "y"), ("y", "x")):
            log = np.genfromtxt(out / name / a / "log.csv", delimiter=",", names=True)
            measured = log[np.isfinite(log["y"])]  # a plant fault leaves a period unmeasured
            gap = {}
            for axis in (a, b):
                f = fine[axis]
                i = np.searchsorted(f["t"], measured["t"] - 1e-9)
                ok = i < len(f)
                gap[axis] = float(np.max(np.abs(measured["y"][ok] - f["y"][i[ok]])))
            assert gap[a] < gap[b], (name, a, gap)


LISTEN = "opc.tcp://127.0.0.1:0"


@pytest.mark.parametrize(
    ("argv", "where"),
    [
        (["twin", "--listen", LISTEN, "--axes", "x,y"], "--axes: axes:"),
        (["twin", "--scenario", "lissajous", "--listen", LISTEN, "--axes", "x,x"], "--axes: axes:"),
    ],
)
def test_a_twin_of_axes_the_scenario_has_not_is_one_line_and_exit_2(
    argv: list[str], where: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and where in err, err


def test_an_opcua_axis_that_is_not_a_name_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = rt.local_args(tmp_path, "127.0.0.1:9", 1.0)
    url = ["--plant-io", "opcua", "--opcua-url", "opc.tcp://127.0.0.1:9"]
    assert main([*args, *url, "--opcua-axis", "x;y"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--opcua-axis: axis:" in err, err
