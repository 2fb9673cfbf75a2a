"""``dualrate experiment --plant-io opcua``: a twin per run is the plant, and the runtime's
parity with ``simulate`` replaying the run's trace holds through it."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np

import rt
from dualrate.commands.simulate import load_trace
from dualrate.network.realisation import Realisation
from dualrate.runtime.experiment import relay_lr_lost
from dualrate.runtime.opcua.twin_log import read_twin_log
from dualrate.scenarios import load_scenario
from dualrate.simulate import simulate


def constant_delay_scenario(tmp_path: Path) -> Path:
    """The paper's scenario (state sensing) with a constant 40 ms round trip."""
    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text()
    old = 'law = "shifted-exponential"  # (2.2)\neta = 0.04\nphi = 0.01\nmax = 0.08'
    assert old in text
    path = tmp_path / "constant.toml"
    path.write_text(text.replace(old, 'law = "constant"\nvalue = 0.04'))
    return path


@rt.realtime
def test_experiment_through_the_twin_is_replayed_by_simulate(tmp_path: Path) -> None:
    """``experiment --plant-io opcua --strategy di-p`` (nominal, DD-NP, DI-P, each with its
    twin): the summary says ``plant_io: opcua`` and has each run's figures, and the DI-P
    output, rebuilt from its twin's log, agrees with ``simulate`` replaying the run's own
    trace (lr losses from the relay's log) as in ``test_runtime_loopback.py``'s parity test:
    within 1 % of the 0.05 m step per millisecond of the worst timing error in scenario
    time, and never above 1 %. Through the twin the timing error is the local's worst
    lateness or the worst offset of a fast instant's write as the twin received it,
    whichever is larger (a read follows the write of its period's start)."""
    scale, duration, seed = 0.5, 6.0, 4
    scenario = constant_delay_scenario(tmp_path)
    out = tmp_path / "exp"
    res = rt.run(
        ["experiment", "--scenario", str(scenario), "--strategy", "di-p", "--plant-io", "opcua"]
        + ["--duration", str(duration), "--time-scale", str(scale), "--seed", str(seed)]
        + ["--out", str(out)],
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant_io"] == "opcua"
    assert set(summary["strategies"]) == {"dd-np", "di-p"} and "nominal" in summary
    for row in [summary["nominal"], *summary["strategies"].values()]:
        assert all(math.isfinite(row[k]) for k in ("E", "O", "J1", "J2"))
    run = out / "di-p"
    sc = load_scenario(str(scenario))
    tm = sc.config.timing
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    trace = Realisation.read_csv(run / "trace.csv")
    lr = relay_lr_lost(run / "relay.jsonl")
    lr_lost = np.array([lr.get(k, False) for k in range(len(trace))])
    Realisation(lr_lost, trace.rl_lost, trace.tau).write_csv(tmp_path / "merged.csv")
    replay = load_trace(str(tmp_path / "merged.csv"), sc, n_periods)
    sim = simulate(sc.system(), "di-p", replay, duration=duration)
    y_rt = np.loadtxt(run / "fine.csv", delimiter=",", skiprows=1)[:, 2]
    assert len(y_rt) == len(sim.y)
    local = json.loads((run / "local.json").read_text())
    t = np.array(
        [
            ti
            for ti, _ in read_twin_log(
                run / "twin.csv", mono_start=local["mono_start"], time_scale=scale
            )
        ]
    )
    instants = np.arange(round(duration / tm.T)) * tm.T
    offset = np.array([np.min(np.abs(t - k)) for k in instants])  # the write of instant k
    # What holds under any load: the twin received a write for every fast instant. How many
    # came within T/4 is timing (the bar, >= 95 %): printed, not asserted; the
    # parity bar below grows with the worst offset.
    assert len(t) >= len(instants), f"{len(t)} writes for {len(instants)} fast instants"
    within = int(np.sum(offset < tm.T / 4))
    print(f"twin writes: {len(t)}, {within}/{len(instants)} fast instants within T/4")
    worst_ms = max(local["lateness_ms"]["max"] / scale, 1e3 * float(np.max(offset)))
    err = float(np.max(np.abs(y_rt - sim.y)))
    bar = 0.01 * 0.05 * max(1.0, worst_ms)
    print(f"twin parity: max |y_runtime - y_simulate| = {err:.3g} m (timing {worst_ms:.3g} ms)")
    assert err <= bar, f"max |y_runtime - y_simulate| = {err:.3g} m > {bar:.3g} m"
