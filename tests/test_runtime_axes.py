"""Figure 12 over UDP: ``experiment`` on the two-axis ``lissajous`` scenario as processes.

As in ``test_runtime_loopback.py`` the assertions compare what the runs' own logs and stats
count, and the parity with ``simulate`` has the bar of the one-axis parity test (1 % of the
amplitude per millisecond of the run's worst lateness in scenario time, never below 1 %).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import rt
from dualrate.cli import main
from dualrate.network.realisation import Realisation
from dualrate.runtime.experiment import (
    Children,
    Run,
    load_result,
    relay_lr_lost,
)
from dualrate.runtime.experiment_axes import run_axes_one
from dualrate.runtime.realtime import rt_priority_available
from dualrate.scenarios import load_scenario

PARITY_SCALE = 0.5


def lost_lr(run: Path) -> list[int]:
    return sorted(k for k, lost in relay_lr_lost(run / "relay.jsonl").items() if lost)


@rt.realtime
def test_experiment_runs_both_axes_on_one_clock(tmp_path: Path) -> None:
    out = tmp_path / "exp"
    res = rt.run(["experiment", "--scenario", "lissajous", "--strategy", "di-p",
                  "--duration", "4", "--time-scale", str(rt.SCALE), "--out", str(out)],
                 timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    for name in ("summary.json", "figure12.png", "figure12-simulated.png", "report.md"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "(figure12.png)" in report and "(figure12-simulated.png)" in report
    summary = json.loads((out / "summary.json").read_text())
    assert summary["axes"] == ["x", "y"] and summary["axes_network"] == "shared"
    assert (summary["complete"], summary["reason"]) == (True, "finished")
    rows = {"nominal": summary["nominal"], **summary["strategies"]}
    assert set(rows) == {"nominal", "dd-np", "di-p"}
    for name, entry in rows.items():
        starts = set()
        for a in ("x", "y"):
            local = json.loads((out / name / a / "local.json").read_text())
            starts.add(local["mono_start"])
            assert local["plant_id"] == {"x": 1, "y": 2}[a]
            pk = entry[a]["packets"]
            # the remote counted for this plant exactly the measurements the relay delivered
            assert pk["sent_lr"] == local["periods"] == 20
            assert pk["recv_lr"] == pk["sent_lr"] - len(lost_lr(out / name / a))
            assert entry[a]["J1"] is not None and entry[a]["E"] >= 0
        assert len(starts) == 1, "both axes start at the same monotonic instant"
        # a shared network: the same seed on both relays loses the same measurements
        assert lost_lr(out / name / "x") == lost_lr(out / name / "y")
        assert entry["path"]["E"] >= 0
    assert lost_lr(out / "di-p" / "x"), "the seed should lose measurements"
    assert rows["nominal"]["x"]["E"] == 0 and rows["nominal"]["path"]["E"] == 0


def constant_delay(name: str, tmp_path: Path) -> Path:
    text = (resources.files("dualrate.scenarios") / f"{name}.toml").read_text()
    old = 'law = "shifted-exponential"  # (2.2)\neta = 0.04\nphi = 0.01\nmax = 0.08'
    assert old in text
    path = tmp_path / f"{name}-constant.toml"
    path.write_text(text.replace(old, 'law = "constant"\nvalue = 0.04'))
    return path


@pytest.fixture(scope="module", params=["lissajous", "lissajous-output"])
def di_p_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """One DI-P run of both axes (state sensing, then output sensing), 6 s at time scale 0.5,
    a constant 40 ms round trip and the scenario's seeded losses."""
    tmp = tmp_path_factory.mktemp(request.param)
    scenario = constant_delay(request.param, tmp)
    children = Children()
    try:
        runs = run_axes_one(
            children, "di-p", scenario=str(scenario), axes=("x", "y"), duration=6.0,
            time_scale=PARITY_SCALE, out=tmp, seed=1, network="independent",
            rt_priority=rt_priority_available(),
        )  # fmt: skip
    finally:
        children.stop_all()
    return scenario, runs


@rt.realtime
@pytest.mark.parametrize("axis", ["x", "y"])
def test_each_axis_replays_through_simulate(
    di_p_run: tuple[Path, dict[str, Run]], axis: str, tmp_path: Path
) -> None:
    """The axis's trace (lr losses from its relay's log) replayed by ``simulate --trace
    --axis``, with the seed of that axis's sensor, gives the run's output within the bar."""
    scenario, runs = di_p_run
    sc = load_scenario(str(scenario))
    run = runs[axis]
    res = load_result(run, sc.config.timing.NT)
    real = res.realisation
    assert real.lr_lost.any() and real.rl_lost.any(), "the seed should lose packets both ways"
    Realisation(real.lr_lost, real.rl_lost, real.tau).write_csv(tmp_path / "trace.csv")
    seed = 1 + {"x": 0, "y": 1}[axis]  # the sensor seed of the axis
    code = main(["simulate", "--scenario", str(scenario), "--axis", axis, "--strategy", "di-p",
                 "--trace", str(tmp_path / "trace.csv"), "--seed", str(seed),
                 "--duration", "6", "--out", str(tmp_path / "sim")])  # fmt: skip
    assert code == 0
    sim = np.loadtxt(tmp_path / "sim" / "di-p.csv", delimiter=",", skiprows=1)
    assert len(sim) == len(res.y)
    np.testing.assert_allclose(sim[:, 1], res.r, rtol=0, atol=1e-10)  # the axis's reference
    err = float(np.max(np.abs(res.y - sim[:, 2])))
    local = json.loads(run.path("local.json").read_text())
    worst_ms = local["lateness_ms"]["max"] / PARITY_SCALE
    bar = 0.01 * 0.05 * max(1.0, worst_ms)
    print(f"{scenario.name} {axis}: max |y_runtime - y_simulate| = {err:.3g} m "
          f"(worst lateness {worst_ms:.3g} ms)")  # fmt: skip
    assert err <= bar, f"max |y_runtime - y_simulate| = {err:.3g} m > {bar:.3g} m"
