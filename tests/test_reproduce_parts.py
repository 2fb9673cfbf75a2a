"""Pieces of the reproduction: Lissajous closure, the runner, [reference_y], reuse of DD-NP."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.errors import InputError
from dualrate.references import Sinusoid
from dualrate.reproduce import lissajous, tables
from dualrate.reproduce.montecarlo import fast_system, run_seeds
from dualrate.scenarios import load_scenario
from dualrate.scenarios.loader import parse
from dualrate.simulate import simulate


@pytest.fixture(scope="module")
def lis() -> lissajous.Lissajous:
    return lissajous.run(load_scenario("lissajous"))


def test_lissajous_nominal_path_closes_on_itself(lis: lissajous.Lissajous) -> None:
    assert lis.period == pytest.approx(20.0)
    assert lis.closure_error("nominal") < 1e-4  # m, against a 0.05 m amplitude
    # The check can fail: a quarter period earlier the path was far from its end point.
    quarter = dataclasses.replace(lis, period=lis.period / 4)
    assert quarter.closure_error("nominal") > 1e-2


def test_lissajous_axes_share_the_realisation(lis: lissajous.Lissajous) -> None:
    for name in ("dd-np", "dd-p", "di-p"):
        rx, ry = lis.x[name].realisation, lis.y[name].realisation
        assert np.array_equal(rx.rl_lost, ry.rl_lost)
        assert np.array_equal(rx.lr_lost, ry.lr_lost)
        assert np.array_equal(np.nan_to_num(rx.tau), np.nan_to_num(ry.tau))


def test_lissajous_saturation_stays_inactive(lis: lissajous.Lissajous) -> None:
    u = max(float(np.abs(r.u).max()) for axis in (lis.x, lis.y) for r in axis.values())
    assert u < 1.0


def test_reference_y_is_parsed() -> None:
    sc = load_scenario("lissajous")
    assert isinstance(sc.reference_y, Sinusoid) and sc.reference_y.frequency == 0.15
    assert load_scenario("paper").reference_y is None


def test_reference_y_unknown_key_names_the_field() -> None:
    import tomllib
    from importlib import resources

    text = (resources.files("dualrate.scenarios") / "lissajous.toml").read_text()
    data = tomllib.loads(text)
    data["reference_y"]["speed"] = 1.0
    with pytest.raises(InputError, match=r"reference_y\.speed"):
        parse("x.toml", data)


def test_lissajous_needs_reference_y() -> None:
    with pytest.raises(InputError, match="reference_y"):
        lissajous.run(load_scenario("paper"))


def test_memo_reference_changes_no_number() -> None:
    sc = load_scenario("paper")
    real = sc.realise(3)
    a = simulate(sc.system(), "dd-p", real, duration=6.0)
    b = simulate(fast_system(sc), "dd-p", real, duration=6.0)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.r, b.r)


def test_pool_and_serial_runs_agree() -> None:
    sc = load_scenario("paper")
    one = run_seeds(sc, [4, 5], ("dd-np", "di-p"), duration=6.0, workers=1)
    two = run_seeds(sc, [4, 5], ("dd-np", "di-p"), duration=6.0, workers=2)
    assert one == two


def test_seeds_give_different_realisations() -> None:
    sc = load_scenario("paper")
    per_seed = run_seeds(sc, [1, 2], ("dd-np",), duration=6.0, workers=1)
    assert per_seed[0]["dd-np"]["E"] != per_seed[1]["dd-np"]["E"]


def test_dd_np_does_not_depend_on_the_horizon() -> None:
    # justifies reusing DD-NP of the H = M Monte Carlo for the H = M + 1 one
    sc = load_scenario("paper")
    real = sc.realise(7)
    cfg = dataclasses.replace(sc.config, H=sc.config.M + 1)
    a = simulate(sc.system(), "dd-np", real, duration=sc.duration)
    b = simulate(sc.system(config=cfg), "dd-np", real, duration=sc.duration)
    assert_allclose(a.y, b.y, rtol=0, atol=0)


def test_grid_seeds_are_independent_per_point() -> None:
    sc = load_scenario("paper")
    a, b = tables.grid_seeds(sc, 0, 5), tables.grid_seeds(sc, 1, 5)
    assert len(set(a) | set(b)) == 10


def test_grid_point_on_the_batch_engine_is_the_reference_simulators_median() -> None:
    """The grid's batch point against its seeds on the reference simulator, one by one."""
    sc = dataclasses.replace(load_scenario("paper"), duration=4.0)
    got = tables.grid(sc, 3, p_values=(0.1, 0.4), M_values=(2,), workers=1)
    for j, p in enumerate((0.1, 0.4)):
        point = sc.variant(p=p, M=2)
        per_seed = run_seeds(
            sc, tables.grid_seeds(sc, j, 3), tables.TABLE1_STRATEGIES,
            config=point.config, network=point.network, workers=1,
        )  # fmt: skip
        for name in ("dd-p", "di-p"):
            for jn in ("J1", "J2"):
                want = np.median([s[name][jn] for s in per_seed])
                assert got[name][f"{jn}_p50"][0][j] == pytest.approx(want, abs=1e-9)
    # the losses differ between the points, and so do the medians
    assert got["dd-p"]["J1_p50"][0][0] != got["dd-p"]["J1_p50"][0][1]


def test_mismatch_reference_is_the_unmismatched_response() -> None:
    sc = load_scenario("paper")
    m = tables.mismatch(sc, sc.realise(), q=(0.0, 30.0), r=(0.0, 12.0))
    E = m.E_W
    assert E[0][0] == 0.0 and E[1][1] > E[0][1] > 0 and E[1][1] > E[1][0] > 0
    assert m.table2()["J3"][1][1] == 0.0


def test_lissajous_axes_follow_their_own_references(lis: lissajous.Lissajous) -> None:
    sc = load_scenario("lissajous")
    assert sc.reference_y is not None
    for axis, ref in ((lis.x, sc.reference), (lis.y, sc.reference_y)):
        res = axis["nominal"]
        assert_allclose(res.r[::997], [ref(float(t)) for t in res.t[::997]], rtol=0, atol=1e-15)
    assert np.abs(lis.x["nominal"].y - lis.y["nominal"].y).max() > 0.01


def test_fast_system_with_mismatch_changes_no_number() -> None:
    sc = load_scenario("paper")
    real = sc.realise(2)
    a = simulate(sc.system(q=20, r=8), "di-p", real, duration=6.0)
    b = simulate(fast_system(sc, q=20, r=8), "di-p", real, duration=6.0)
    c = simulate(fast_system(sc, q=20, r=8), "di-p", real, duration=6.0)
    assert np.array_equal(a.y, b.y) and np.array_equal(b.y, c.y)


def _paper_numbers() -> set[float]:
    """Every non-integer number of the paper's tables (integers such as 0 or 100 are too
    common in text to tell apart)."""
    from dualrate import paper_values

    out: set[float] = set()

    def walk(v: object) -> None:
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list | tuple):
            for x in v:
                walk(x)
        elif isinstance(v, float) and v != int(v):
            out.add(v)

    for name in ("TABLE1", "TABLE2", "TABLE3", "TABLE4"):
        walk(getattr(paper_values, name))
    return out


@pytest.mark.parametrize("module", ["report", "bars", "render"])
def test_the_report_quotes_no_paper_figure_of_its_own(module: str) -> None:
    """The paper's numbers come from paper_values; a copy in the report could drift."""
    import ast
    import importlib
    import re
    from pathlib import Path

    mod = importlib.import_module(f"dualrate.reproduce.{module}")
    assert mod.__file__ is not None
    tree = ast.parse(Path(mod.__file__).read_text())
    found: set[float] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
            found.add(float(node.value))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            found.update(float(x) for x in re.findall(r"\d+\.\d+", node.value))
    paper = _paper_numbers()
    assert 42.09 in paper and 0.02 in paper  # the check can fail
    assert found & paper == set()
