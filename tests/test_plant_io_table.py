"""The scenario's ``[plant_io]`` table: defaults, strict keys, field-named errors, written back."""

from __future__ import annotations

from pathlib import Path

import pytest

from dualrate.errors import InputError
from dualrate.scenarios import load_scenario
from dualrate.scenarios.loader import read_document, resources
from dualrate.scenarios.plant_io import PlantIOConfig
from dualrate.scenarios.writer import write_scenario

EXPERIMENT = (resources.files("dualrate.scenarios") / "experiment.toml").read_text()


def with_table(tmp_path: Path, table: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(EXPERIMENT + "\n[plant_io]\n" + table)
    return path


def test_no_table_is_the_simulated_plant() -> None:
    assert load_scenario("experiment").plant_io == PlantIOConfig()


def test_every_key_is_read(tmp_path: Path) -> None:
    path = with_table(
        tmp_path,
        'kind = "opcua"\nurl = "opc.tcp://10.0.0.2:4840"\ny_node = "ns=3;s=pos"\n'
        'u_node = "ns=3;s=act"\nx_node = "ns=3;s=state"\nfail_safe = "zero"\ntimeout = 0.02\n'
        'certificate = "c.pem"\nprivate_key = "k.pem"\ntarget = "rig:Driver"\n',
    )
    assert load_scenario(path).plant_io == PlantIOConfig(
        "opcua",
        url="opc.tcp://10.0.0.2:4840",
        y_node="ns=3;s=pos",
        u_node="ns=3;s=act",
        x_node="ns=3;s=state",
        target="rig:Driver",
        fail_safe="zero",
        timeout=0.02,
        certificate="c.pem",
        private_key="k.pem",
    )


def test_python_kind_with_its_target(tmp_path: Path) -> None:
    cfg = load_scenario(with_table(tmp_path, 'kind = "python"\ntarget = "a.b:C"\n')).plant_io
    assert (cfg.kind, cfg.target, cfg.url) == ("python", "a.b:C", None)


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ('kind = "modbus"\n', "plant_io.kind"),
        ("kind = 1\n", "plant_io.kind"),
        ('colour = "red"\n', "plant_io.colour"),
        ('url = "http://x:1"\n', "plant_io.url"),
        ('kind = "python"\n', "plant_io.target"),
        ('target = "nocolon"\n', "plant_io.target"),
        ('target = "a b:C"\n', "plant_io.target"),
        ('fail_safe = "drop"\n', "plant_io.fail_safe"),
        ("timeout = 0\n", "plant_io.timeout"),
        ('timeout = "1"\n', "plant_io.timeout"),
        ('certificate = "c.pem"\n', "plant_io.certificate"),
        ("y_node = 2\n", "plant_io.y_node"),
    ],
)
def test_bad_tables_name_the_field(tmp_path: Path, table: str, field: str) -> None:
    with pytest.raises(InputError, match=rf"s\.toml: {field}: "):
        load_scenario(with_table(tmp_path, table))


def test_the_table_is_written_back(tmp_path: Path) -> None:
    path = with_table(tmp_path, 'kind = "python"\ntarget = "rig:Driver"\nfail_safe = "zero"\n')
    sc = load_scenario(path)
    back = write_scenario(tmp_path / "v.toml", sc.variant(p=0.1), read_document(path)[0])
    assert back.plant_io == sc.plant_io
    assert back.plant_io.target == "rig:Driver"
