"""The digital twin: ``dualrate twin`` as a process, and :class:`Twin` with two axes."""

from __future__ import annotations

import csv
import time
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

import rt
from dualrate.cli import main
from dualrate.runtime.opcua.client import OpcUaPlant
from dualrate.runtime.opcua.twin import NAMESPACE_URI, Twin
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.scenarios import load_scenario
from dualrate.scenarios.plant_io import PlantIOConfig, node_ids


@rt.realtime
def test_the_twin_command_integrates_the_plant_exactly_between_writes(tmp_path: Path) -> None:
    """``dualrate twin`` at time scale 0.5 prints its URL first, serves the documented
    nodes in namespace 2, and its position after a step of the action lies between the
    plant's (``SimulatedPlant``) at the earliest and the latest scenario time the read can
    have happened since the write (the client's clock brackets both; the step response of
    this plant rises monotonically). Its log has one row per write, and every logged
    position is the exact ZOH response to the writes before it, at the logged times (to
    1e-12 m). SIGTERM ends it with exit 0."""
    scale = 0.5
    log = tmp_path / "twin.csv"
    plant = load_scenario("experiment").plant()
    with rt.Processes() as procs:
        twin = procs.start(
            ["twin", "--listen", "opc.tcp://127.0.0.1:0", "--time-scale", str(scale)]
            + ["--log", str(log)]
        )
        url = rt.address(twin)
        assert url.startswith("opc.tcp://127.0.0.1:")
        client = OpcUaPlant(PlantIOConfig(kind="opcua", url=url), measures="state", timeout=2.0)
        client.open()
        try:
            assert client._loop is not None and client._client is not None
            spaces = client._loop.run_until_complete(client._client.get_namespace_array())
            assert spaces[2] == NAMESPACE_URI
            w0 = time.monotonic()
            client.write(0.5, 0.0)
            client.flush()
            w1 = time.monotonic()
            time.sleep(0.1)
            r0 = time.monotonic()
            y, x = client.read(0.0)
            r1 = time.monotonic()
            client.write(-0.3, 0.0)
            time.sleep(0.05)
            client.write(0.1, 0.0)
            client.flush()
        finally:
            client.close()
        assert rt.stop(twin) == 0
    assert len(x) == 2

    def y_at(seconds: float) -> float:
        sim = SimulatedPlant(plant)
        sim.write(0.5, 0.0)
        return sim.read(seconds)[0]

    lo, hi = y_at((r0 - w1) / scale), y_at((r1 - w0) / scale)
    assert lo - 1e-12 <= y <= hi + 1e-12, (lo, y, hi)
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["t", "u", "y", "wall"]
    assert [float(r["u"]) for r in rows] == [0.5, -0.3, 0.1]
    t = [float(r["t"]) for r in rows]
    assert t[0] == 0.0 and t == sorted(t)
    sim = SimulatedPlant(plant)
    logged = []
    for r in rows:
        logged.append(sim.read(float(r["t"]))[0])
        sim.write(float(r["u"]), float(r["t"]))
    assert_allclose([float(r["y"]) for r in rows], logged, rtol=0, atol=1e-12)


def test_a_two_axis_twin_names_its_nodes_by_axis(tmp_path: Path) -> None:
    """Axes ``x`` and ``y`` serve ``dualrate.x.{y,u,x}`` and ``dualrate.y.{y,u,x}``; a write
    to one axis moves that axis only, and the log names the axis of each write."""
    sc = load_scenario("experiment")
    twin = Twin([("x", sc.plant()), ("y", sc.plant())], log=tmp_path / "twin.csv")
    url = twin.start()
    plants = {}
    try:
        for axis in ("x", "y"):
            y_node, u_node, x_node = node_ids(axis)
            cfg = PlantIOConfig(kind="opcua", url=url, y_node=y_node, u_node=u_node, x_node=x_node)
            plants[axis] = OpcUaPlant(cfg, measures="state", timeout=2.0)
            plants[axis].open()
        plants["x"].write(0.8, 0.0)
        time.sleep(0.05)
        yx, _ = plants["x"].read(0.0)
        yy, xy = plants["y"].read(0.0)
    finally:
        for p in plants.values():
            p.close()
        twin.stop()
    assert node_ids("x") == ("ns=2;s=dualrate.x.y", "ns=2;s=dualrate.x.u", "ns=2;s=dualrate.x.x")
    assert yx > 0 and yy == 0.0 and xy == (0.0, 0.0)
    with open(tmp_path / "twin.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["axis"], float(r["u"])) for r in rows] == [("x", 0.8)]


@pytest.mark.parametrize(
    "argv",
    [
        ["--listen", "127.0.0.1:4840"],
        ["--listen", "opc.tcp://127.0.0.1"],
        ["--listen", "opc.tcp://127.0.0.1:0", "--time-scale", "0"],
        ["--listen", "opc.tcp://127.0.0.1:0", "--opcua-cert", "c.der"],
    ],
)
def test_twin_bad_input_is_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["twin", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dualrate twin: error:") and err.count("\n") == 1
