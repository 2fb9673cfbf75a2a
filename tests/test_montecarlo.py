"""``dualrate montecarlo``: the statistics JSON, checked against the reference simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.cli import main
from dualrate.scenarios import load_scenario
from dualrate.simulate import simulate
from dualrate.simulate.montecarlo import STATS, describe
from dualrate.summary import summarise


def test_json_matches_reference_runs(tmp_path: Path) -> None:
    """Run i is `simulate --seed SEED+i`; the statistics are those of the reference runs."""
    code = main(
        ["montecarlo", "--runs", "6", "--duration", "4", "--seed", "40", "--out", str(tmp_path)]
    )
    assert code == 0
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert doc["runs"] == 6
    assert {"nominal", "dd-np", "dd-p", "di-p"} <= set(doc)
    sc = load_scenario("paper")
    system = sc.system()
    per: dict[str, dict[str, list[float]]] = {}
    for i in range(6):
        real = sc.realise(40 + i, duration=4.0)
        res = {
            s: simulate(system, s, real, duration=4.0) for s in ("nominal", "dd-np", "dd-p", "di-p")
        }
        for s, row in summarise(res, system.reference).items():
            for m in ("J1", "J2", "E", "O"):
                per.setdefault(s, {}).setdefault(m, []).append(float(row[m]))  # type: ignore[arg-type]
    for s in ("dd-np", "dd-p", "di-p"):
        for m in ("J1", "J2", "E", "O"):
            want = describe(np.array(per[s][m]))
            got = doc[s][m]
            assert set(got) == set(STATS)
            for stat in STATS:
                assert_allclose(
                    got[stat], want[stat], rtol=1e-7, atol=1e-9, err_msg=f"{s} {m} {stat}"
                )


def test_single_strategy_also_runs_nominal_and_dd_np(tmp_path: Path) -> None:
    assert (
        main(
            [
                "montecarlo",
                "--strategy",
                "di-p",
                "--runs",
                "3",
                "--duration",
                "2",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    doc = json.loads((tmp_path / "montecarlo.json").read_text())
    assert set(doc) - {"meta"} == {"runs", "nominal", "dd-np", "di-p"}
    assert doc["dd-np"]["J1"]["p50"] == 0.0


@pytest.mark.parametrize(
    "argv",
    [["--runs", "0"], ["--duration", "-1"], ["--q", "120"], ["--scenario", "nope.toml"]],
)
def test_bad_input_exits_2(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["montecarlo", *argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


def test_describe_ignores_nan() -> None:
    d = describe(np.array([1.0, np.nan, 3.0]))
    assert d["p50"] == 2.0 and d["mean"] == 2.0
    assert describe(np.array([np.nan]))["mean"] is None
