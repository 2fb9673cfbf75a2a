"""Scenario files: the built-ins, strict keys and field-named errors."""

from __future__ import annotations

import pytest

from dualrate.errors import InputError
from dualrate.scenarios import builtin_names, load_scenario
from dualrate.scenarios.loader import resources

PAPER = (resources.files("dualrate.scenarios") / "paper.toml").read_text()


def test_builtins() -> None:
    assert {"paper", "experiment"} <= set(builtin_names())
    p, e = load_scenario("paper"), load_scenario("experiment")
    assert p.model.actuation.saturation == 1.0 and not p.model.actuation.dead_zone
    assert e.model.actuation.dead_zone == 0.06
    assert p.config.timing.NT == pytest.approx(0.2)
    assert p.config.horizon == p.config.M == 3
    assert p.config.tau_mode == pytest.approx(0.04)
    assert p.config.wait_dd == pytest.approx(0.099)
    assert p.network.lr.p == p.network.rl.p == 0.3  # type: ignore[attr-defined]
    for key in ("reference", "duration", "eta_phi"):
        assert key in p.choices


def write(tmp_path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("Kp = 12.0", "Kp = 12.0\nKpp = 1.0", "controller.Kpp"),
        ("[plant]", "[plant]\ncolour = 'red'", "plant.colour"),
        ("T = 0.1 ", "T = -0.1 ", "timing.T"),
        ("t = 0.001 ", "t = 0.0 ", "timing.t"),
        ("t = 0.001 ", "t = 0.003 ", "timing.t"),
        ("max = 0.08", "max = 0.25", "network.delay.max"),
        ("p = 0.3\n# max", "p = 1.5\n# max", "network.lr.p"),
        ("Ti = 3.5", "Ti = 0.0", "controller.Ti"),
        ('law = "shifted-exponential"', 'law = "pareto"', "network.delay.law"),
        ("N = 2 ", "N = 2.5 ", "timing.N"),
    ],
)
def test_bad_values_name_the_field(tmp_path, old: str, new: str, field: str) -> None:
    assert old in PAPER
    with pytest.raises(InputError) as err:
        load_scenario(write(tmp_path, PAPER.replace(old, new, 1)))
    assert err.value.field == field


def test_missing_file_and_bad_toml(tmp_path) -> None:
    with pytest.raises(InputError, match="file"):
        load_scenario(tmp_path / "none.toml")
    with pytest.raises(InputError, match="toml"):
        load_scenario(write(tmp_path, "name = \n"))


GE_LINK = '[network.lr]\nmodel = "gilbert-elliott"\np = 0.05\nr = 0.4\n'


def test_a_link_may_be_a_gilbert_elliott_channel(tmp_path) -> None:
    from dualrate.network.loss import Bernoulli, GilbertElliott

    sc = load_scenario(write(tmp_path, PAPER.replace("[network.lr]\np = 0.3\n", GE_LINK, 1)))
    assert sc.network.lr == GilbertElliott(p=0.05, r=0.4, h=0.0, k=1.0, max_consecutive=3)
    assert sc.network.rl == Bernoulli(0.3, 3)


@pytest.mark.parametrize(
    ("link", "field"),
    [
        ('[network.lr]\nmodel = "gilbert-elliott"\nr = 0.4\n', "network.lr.p"),
        ('[network.lr]\nmodel = "gilbert-elliott"\np = 1.5\nr = 0.4\n', "network.lr.p"),
        ('[network.lr]\nmodel = "gilbert-elliott"\np = 0.0\nr = 0.0\n', "network.lr.r"),
        ('[network.lr]\nmodel = "gilbert-elliott"\np = 0.1\nr = 0.4\nh = 0.0\nk = 0.0\n',
         "network.lr.k"),
        ('[network.lr]\nmodel = "gilbert-elliott"\np = 0.1\nr = 0.4\nq = 1\n', "network.lr.q"),
        ('[network.lr]\nmodel = "markov"\np = 0.1\n', "network.lr.model"),
    ],
)  # fmt: skip
def test_a_bad_gilbert_elliott_link_names_the_field(tmp_path, link: str, field: str) -> None:
    with pytest.raises(InputError) as err:
        load_scenario(write(tmp_path, PAPER.replace("[network.lr]\np = 0.3\n", link, 1)))
    assert err.value.field == field


def test_a_gilbert_elliott_scenario_is_written_and_read_back(tmp_path) -> None:
    import tomllib

    from dualrate.scenarios.writer import write_scenario

    text = PAPER.replace("[network.lr]\np = 0.3\n", GE_LINK, 1)
    sc = load_scenario(write(tmp_path, text))
    back = write_scenario(tmp_path / "out.toml", sc, tomllib.loads(text))
    assert back.network == sc.network


def test_simulate_and_montecarlo_run_a_gilbert_elliott_scenario(tmp_path, capsys) -> None:
    """The scalar simulator and the batch engine agree on the same draws."""
    import json

    from dualrate.cli import main

    path = write(tmp_path, PAPER.replace("[network.lr]\np = 0.3\n", GE_LINK, 1))
    common = ["--scenario", str(path), "--duration", "4"]
    sim = ["simulate", *common, "--strategy", "all", "--seed", "7", "--out", str(tmp_path / "s")]
    assert main(sim) == 0
    one = json.loads((tmp_path / "s" / "summary.json").read_text())
    mc = ["montecarlo", *common, "--strategy", "di-p", "--runs", "1", "--seed", "7"]
    mc += ["--out", str(tmp_path / "m")]
    assert main(mc) == 0
    batch = json.loads((tmp_path / "m" / "montecarlo.json").read_text())
    assert batch["di-p"]["E"]["p50"] == pytest.approx(one["di-p"]["E"], rel=1e-9, abs=1e-12)
    assert one["dd-np"]["E"] > 0  # the channel lost packets
