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
