"""``dualrate reproduce``: schema of the JSON files, figures, report, qualitative order."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from dualrate import paper_values
from dualrate.cli import main
from dualrate.reproduce.bars import bars

FIGURES = ("figure6.png", "figure7.png", "figure8.png", "figure9.png", "figure12.png")
BAND_KEYS = {"p5", "p25", "p50", "p75", "p95"}


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("reproduce")
    code = main(
        [
            "reproduce",
            "--seeds",
            "5",
            "--grid-seeds",
            "1",
            "--mismatch-seeds",
            "2",
            "--out",
            str(d),
        ]
    )
    assert code == 0
    return d


def _load(out: Path, name: str) -> dict:
    return json.loads((out / name).read_text())


def test_table1_schema(out: Path) -> None:
    t1 = _load(out, "table1.json")
    assert set(t1) == {"paper", "ours", "montecarlo"}
    assert t1["paper"] == paper_values.TABLE1
    assert set(t1["ours"]) == {"dd-np", "dd-p", "di-p"}
    for row in t1["ours"].values():
        assert set(row) == {"E", "J1", "O", "J2"}
        assert all(isinstance(v, float) for v in row.values())
    mc = t1["montecarlo"]
    assert mc["seeds"] == 5
    for name in ("dd-p", "di-p"):
        assert set(mc[name]) == {"J1", "J2"}
        for j in ("J1", "J2"):
            band = mc[name][j]
            assert set(band) == BAND_KEYS
            vals = [band[k] for k in ("p5", "p25", "p50", "p75", "p95")]
            assert vals == sorted(vals)


@pytest.mark.parametrize(
    ("name", "value", "index"), [("table2.json", "E", "J3"), ("table3.json", "O", "J4")]
)
def test_mismatch_table_schema(out: Path, name: str, value: str, index: str) -> None:
    tab = _load(out, name)
    assert set(tab) == {"q", "r", value, index, "paper"}
    assert tab["q"] == [0, 20, 30] and tab["r"] == [0, 8, 12]
    for key in (value, index):
        assert np.asarray(tab[key]).shape == (3, 3)
    assert tab[value][0][0] == 0.0
    assert tab[index][0][0] == 100.0 and tab[index][2][2] == 0.0


@pytest.mark.parametrize("fig", FIGURES)
def test_figures_are_nonempty_images(out: Path, fig: str) -> None:
    path = out / fig
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas


def test_report_links_figures_and_has_tables(out: Path) -> None:
    text = (out / "report.md").read_text()
    for fig in FIGURES:
        assert f"({fig})" in text
    for heading in (
        "## Table 1",
        "## Table 2",
        "## Table 3",
        "H = M + 1",
        "Median J1 over p and M",
    ):
        assert heading in text
    assert "42.09" in text and "54.94" in text and "52.19" in text


def test_fast_run_keeps_the_qualitative_order(out: Path) -> None:
    t1 = _load(out, "table1.json")
    ours, mc = t1["ours"], t1["montecarlo"]
    for j in ("J1", "J2"):
        assert ours["dd-np"][j] < ours["dd-p"][j] < ours["di-p"][j]
        assert mc["dd-p"][j]["p50"] < mc["di-p"][j]["p50"]
    assert ours["dd-np"]["E"] > ours["dd-p"]["E"] > ours["di-p"]["E"]
    for name, index in (("table2.json", "J3"), ("table3.json", "J4")):
        J = np.asarray(_load(out, name)[index])
        assert np.all(np.diff(J, axis=0) < 0)  # more tau mismatch, worse
        assert np.all(np.diff(J, axis=1) < 0)  # more gain mismatch, worse


def test_beyond_json_has_the_grid_and_the_horizon_study(out: Path) -> None:
    b = _load(out, "beyond.json")
    assert b["table1_H"]["H"] == 4
    g = b["grid"]
    assert g["p"] == [0.1, 0.2, 0.3, 0.4, 0.5] and g["M"] == [1, 2, 3, 4, 5]
    assert np.asarray(g["di-p"]["J1_p50"]).shape == (5, 5)
    # H = M + 1 removes the only gap between DI-P and nominal (docs/design.md, finding 1)
    assert b["table1_H"]["ours"]["di-p"]["E"] < 1e-6


def test_bars_can_fail() -> None:
    t1 = {
        "paper": paper_values.TABLE1,
        "ours": {
            "dd-np": {"E": 1.0, "J1": 0.0, "O": 1.0, "J2": 0.0},
            "dd-p": {"E": 0.5, "J1": 50.0, "O": 0.5, "J2": 50.0},
            "di-p": {"E": 0.1, "J1": 90.0, "O": 0.1, "J2": 99.0},
        },
        "montecarlo": {
            "seeds": 3,
            "dd-p": {j: dict.fromkeys(BAND_KEYS, 50.0) for j in ("J1", "J2")},
            "di-p": {j: dict.fromkeys(BAND_KEYS, 99.0) for j in ("J1", "J2")},
        },
    }
    t2 = {**paper_values.TABLE2, "paper": paper_values.TABLE2}
    t3 = {**paper_values.TABLE3, "paper": paper_values.TABLE3}
    t3["J4"] = [[100.0, 52.19, 21.97], [85.16, 35.71, 17.14], [77.47, 28.57, 0.0]]
    met = {b.name: b.met for b in bars(t1, t2, t3)}
    assert met == {
        "DI-P: J1 >= 98 and J2 >= 98": False,
        "DD-P strictly between DD-NP and DI-P": True,
        "paper's DD-P (J1 42.09, J2 85.64) inside our 5-95 % band": False,
        "every J3 and J4 cell within 8 points of the paper": False,
    }


@pytest.mark.parametrize(
    "argv",
    [["--seeds", "1"], ["--grid-seeds", "0"], ["--workers", "0"]],
)
def test_bad_arguments_exit_2(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reproduce", *argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


def test_one_worker_and_two_write_the_same_tables(tmp_path: Path) -> None:
    """On two processes the studies run on a thread beside the figures and the serial
    tables; on one, in this process after them: the same numbers either way."""
    small = ["--seeds", "2", "--grid-seeds", "1", "--mismatch-seeds", "0", "--sensing-seeds", "0"]
    docs = []
    for workers in ("1", "2"):
        d = tmp_path / workers
        assert main(["reproduce", *small, "--workers", workers, "--out", str(d)]) == 0
        beyond = _load(d, "beyond.json")
        assert beyond.pop("timings_s")
        docs.append([beyond, *(_load(d, f"table{n}.json") for n in (1, 2, 3))])
    assert docs[0] == docs[1]
