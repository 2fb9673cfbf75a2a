"""Figure 12 over UDP: the two axes of a ``[reference_y]`` scenario as two plants of one
control system (``dualrate experiment --scenario lissajous``).

Per strategy, :func:`run_axes_one` starts **one remote** serving both plant ids
(``remote --axes x,y``: plant 1 is the X axis, plant 2 the Y axis), **one impairment relay
per axis** in front of it, and **one local per axis** (``local --axis A``), both anchored on
the same ``CLOCK_MONOTONIC`` instant, so that the two axes run on one clock: their periods
begin at the same instants. The instant is given once both are set up
(:func:`start_together`, ``--start-at -``). The relay of axis ``i`` (0 for X, 1 for Y) is seeded
``seed`` when the scenario's axes share one network (``[axes] network = "shared"``: the same
losses and delays on both axes, as one packet per period would see) and ``seed + i`` when they
are independent (the seeds a single relay would give its flows 0 and 1); the sensor of axis
``i`` always draws from ``seed + i``. With SCHED_FIFO the remote and the relays run at
``rt_priority`` and the locals one above (:func:`local_priority`). The pieces are
:mod:`dualrate.runtime.experiment`'s: :class:`~dualrate.runtime.children.Children`,
:class:`~dualrate.runtime.experiment.Run` (one per axis, ``DIR/<strategy>/<axis>/``),
:func:`~dualrate.runtime.experiment.load_result` and :func:`~dualrate.runtime.experiment.figures`.

:func:`summarise_axes` gives E, O, J1, J2 per axis and strategy (as the one-axis experiment,
:func:`dualrate.summary.summarise` on the output at the basic period) and the **path error**:
``E_path = sum_Gamma sqrt((x - x_nom)^2 + (y - y_nom)^2)``, the Euclidean distance to the
nominal path summed over the same Gamma as E (every basic period of the run), with
``J1_path = 100 - 100 E_path / E_path(DD-NP)``.

>>> relay_seeds(("x", "y"), 1, "shared"), relay_seeds(("x", "y"), 1, "independent")
({'x': 1, 'y': 1}, {'x': 1, 'y': 2})
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dualrate.metrics import relative_index
from dualrate.runtime.children import ChildError, Children, _last_line, _read_address, _read_line
from dualrate.runtime.dashboard.options import axis_dashboard
from dualrate.runtime.experiment import Run, figures, load_result, run_each
from dualrate.runtime.keys import write_key
from dualrate.scenarios import Scenario, load_scenario
from dualrate.scenarios.axes import AXIS_PLANT_IDS, axes_of, axis_scenario
from dualrate.simulate.result import SimulationResult
from dualrate.summary import summarise

START_LEAD = 1.0
"""Wall seconds from the moment every local said it is set up (``--start-at -``) to their
common scenario time 0: enough to hand each the instant on stdin, and for it to open its
outputs, on a loaded machine."""

READY_TIMEOUT = 120.0
"""Wall seconds a local may take to import and set up before the experiment gives up."""

LocalArgs = Callable[[str], Sequence[str]]
"""Extra ``dualrate local`` arguments of one axis (the hook for a plant-I/O driver per axis)."""


def relay_seeds(axes: Sequence[str], seed: int, network: str) -> dict[str, int]:
    """The relay seed of each axis: ``seed`` on every axis of a shared network, else
    ``seed + i`` for the i-th axis."""
    return {a: seed if network == "shared" else seed + i for i, a in enumerate(axes)}


def local_priority(rt_priority: int) -> int:
    """The locals' SCHED_FIFO priority: one above the remote's, so that the remote, answering
    two plants, never holds a core an actuation is due on (SCHED_FIFO does not preempt at
    one priority); 0 (normal scheduling) stays 0.

    >>> local_priority(10), local_priority(0)
    (11, 0)
    """
    return rt_priority + 1 if 0 < rt_priority < 99 else rt_priority


def run_axes_one(
    children: Children,
    strategy: str,
    *,
    scenario: str,
    axes: Sequence[str],
    duration: float,
    time_scale: float,
    out: Path,
    seed: int,
    network: str,
    rt_priority: int,
    local_args: LocalArgs | None = None,
    lead: float = START_LEAD,
    plant_io: str = "sim",
    dashboard: str | None = None,
) -> dict[str, Run]:
    """One remote, a relay and a local per axis for one strategy; returns each axis's
    :class:`Run` (``out/<strategy>/<axis>/``; the remote's stats and the link key are in
    ``out/<strategy>/``). ``nominal`` runs without impairment. ``local_args(axis)`` adds
    arguments to that axis's local. With ``plant_io="opcua"`` one twin serving every axis
    (``twin --axes``, its log ``out/<strategy>/twin.csv``) is the plant: each local drives its
    axis's nodes (``--opcua-axis``), and each axis's ``fine.csv`` is rebuilt from the twin's
    log of that axis. With ``dashboard`` (``HOST:PORT``) the local of the i-th axis serves the
    live page on ``PORT + i``, labelled with the strategy and the axis."""
    folder = out / strategy
    folder.mkdir(parents=True, exist_ok=True)
    key_file = folder / "link.key"
    write_key(key_file)
    common = ["--scenario", scenario, "--time-scale", f"{time_scale:g}"]
    rt = ["--rt-priority", str(rt_priority)]
    rt_local = ["--rt-priority", str(local_priority(rt_priority))]
    keyed = ["--key-file", str(key_file)]
    twin = None
    if plant_io == "opcua":
        twin_args = ["--axes", ",".join(axes), "--listen", "opc.tcp://127.0.0.1:0"]
        twin_args += ["--log", str(folder / "twin.csv")]
        twin = children.start("twin", ["twin", *common, *rt, *twin_args], folder / "twin.err")
        url = _read_address("twin", twin, folder / "twin.err", 60.0)
    remote = children.start(
        "remote",
        [
            "remote", *common, *rt, *keyed, "--strategy", strategy, "--listen", "127.0.0.1:0",
            "--axes", ",".join(axes), "--stats", str(folder / "remote.json"),
        ],
        folder / "remote.err",
    )  # fmt: skip
    remote_addr = _read_address("remote", remote, folder / "remote.err", 30.0)
    seeds = relay_seeds(axes, seed, network)
    runs: dict[str, Run] = {}
    relays: dict[str, subprocess.Popen[str]] = {}
    addrs: dict[str, str] = {}
    for a in axes:
        run = runs[a] = Run(strategy, folder / a)
        run.folder.mkdir(exist_ok=True)
        relay_args = [
            "relay", *common, *rt, "--listen", "127.0.0.1:0", "--to", remote_addr,
            "--seed", str(seeds[a]), "--log", str(run.path("relay.jsonl")),
            "--stats", str(run.path("relay.json")),
        ]  # fmt: skip
        if strategy == "nominal":
            relay_args.append("--no-impairment")
        relays[a] = children.start(f"relay {a}", relay_args, run.path("relay.err"))
        addrs[a] = _read_address(f"relay {a}", relays[a], run.path("relay.err"), 30.0)
    locals_: dict[str, subprocess.Popen[str]] = {}
    for i, a in enumerate(axes):
        run = runs[a]
        args = [
            "local", *common, *rt_local, *keyed, "--strategy", strategy, "--remote", addrs[a],
            "--axis", a, "--plant-id", str(AXIS_PLANT_IDS[a]), "--start-at", "-",
            "--duration", f"{duration:g}", "--seed", str(seed + i),
            "--log", str(run.path("log.csv")), "--stats", str(run.path("local.json")),
            "--trace", str(run.path("trace.csv")),
            *(["--fine-log", str(run.path("fine.csv"))] if twin is None else
              ["--plant-io", "opcua", "--opcua-url", url, "--opcua-axis", a]),
            *([] if local_args is None else local_args(a)),
            *([] if dashboard is None else
              ["--dashboard", axis_dashboard(dashboard, i),
               "--dashboard-label", f"experiment: {strategy}, axis {a}"]),
        ]  # fmt: skip
        locals_[a] = children.start(f"local {a}", args, run.path("local.err"), stdin=True)
    start_at = start_together(locals_, {a: runs[a].path("local.err") for a in axes}, lead)
    for a, p in locals_.items():
        wait = max(1.0, start_at - time.monotonic()) + duration * time_scale + 120.0
        try:
            code = p.wait(wait)
        except subprocess.TimeoutExpired:
            raise ChildError(f"local {a} did not finish in time") from None
        if code != 0:
            raise ChildError(f"local {a} exited {code}: {_last_line(runs[a].path('local.err'))}")
    for name, p, err in [
        *((f"relay {a}", relays[a], runs[a].path("relay.err")) for a in axes),
        ("remote", remote, folder / "remote.err"),
        *([] if twin is None else [("twin", twin, folder / "twin.err")]),
    ]:
        rc = children.stop(p)
        if rc != 0:
            raise ChildError(f"{name} exited {rc}: {_last_line(err)}")
    if twin is not None:
        from dualrate.runtime.opcua.twin_log import fine_log_of_run

        sc = load_scenario(scenario)
        for a in axes:
            twin_log = folder / "twin.csv"
            fine_log_of_run(runs[a].folder, axis_scenario(sc, a), duration, twin=twin_log, axis=a)
    return runs


def start_together(
    locals_: dict[str, subprocess.Popen[str]], errs: dict[str, Path], lead: float
) -> float:
    """Wait until every local (``--start-at -``) said it is set up, then give each the
    instant of scenario time 0, ``lead`` s from now, on its stdin; returns the instant. A
    local that exits or takes over :data:`READY_TIMEOUT` s raises :class:`ChildError`. On a
    loaded machine a local can take seconds to import: an instant fixed before the launch
    could pass before it is ready."""
    for a, p in locals_.items():
        _read_line(f"local {a}", p, errs[a], "dualrate local: ready", READY_TIMEOUT)
    start_at = time.monotonic() + lead
    for a, p in locals_.items():
        assert p.stdin is not None
        try:
            p.stdin.write(f"{start_at:.6f}\n")
            p.stdin.close()
        except BrokenPipeError:
            raise ChildError(f"local {a} exited: {_last_line(errs[a])}") from None
    return start_at


def path_error(x: np.ndarray, y: np.ndarray, x_nom: np.ndarray, y_nom: np.ndarray) -> float:
    """``E_path = sum_Gamma sqrt((x - x_nom)^2 + (y - y_nom)^2)`` (m), over every sample.

    >>> path_error(np.array([3.0, 0.0]), np.array([4.0, 1.0]), np.zeros(2), np.zeros(2))
    6.0
    """
    return float(np.sum(np.hypot(x - x_nom, y - y_nom)))


def summarise_axes(
    runs: dict[str, dict[str, Run]], sc: Scenario, axes: Sequence[str]
) -> tuple[dict[str, Any], dict[str, dict[str, SimulationResult]]]:
    """The ``summary.json`` content (per strategy: each axis's E, O, J1, J2, packets and
    timing, and the ``path`` error), and the responses by axis and strategy."""
    NT = sc.config.timing.NT
    loaded = {a: {name: load_result(r[a], NT) for name, r in runs.items()} for a in axes}
    n = min(len(res.t) for by_name in loaded.values() for res in by_name.values())
    results = {
        a: {
            name: SimulationResult(
                r.strategy, r.t[:n], r.r[:n], r.y[:n], r.u[:n], r.source, r.realisation, r.NT
            )
            for name, r in by_name.items()
        }
        for a, by_name in loaded.items()
    }
    idx = {a: summarise(results[a], axis_scenario(sc, a).reference) for a in axes}
    E_path: dict[str, float] = {}
    if len(axes) == 2 and "nominal" in runs:
        xa, ya = results[axes[0]], results[axes[1]]
        for name in runs:
            E_path[name] = path_error(xa[name].y, ya[name].y, xa["nominal"].y, ya["nominal"].y)
    out: dict[str, Any] = {"transport": "udp", "axes": list(axes), "strategies": {}}
    for name, by_axis in runs.items():
        entry: dict[str, Any] = {}
        for a in axes:
            run = by_axis[a]
            remote = Run(name, run.folder.parent).json("remote.json")
            local = run.json("local.json")
            row = {k: idx[a][name][k] for k in ("J1", "J2", "E", "O")}
            row.update(figures(run, local, remote))
            row["sources"] = local.get("sources")
            entry[a] = row
        if E_path:
            J = relative_index(E_path[name], E_path["dd-np"]) if "dd-np" in E_path else None
            entry["path"] = {"E": E_path[name], "J1": J}
        if name == "nominal":
            out["nominal"] = entry
        else:
            out["strategies"][name] = entry
    out["samples"] = n
    return out, results


def run_axes_experiment(
    strategies: Sequence[str],
    *,
    scenario: str,
    duration: float,
    time_scale: float,
    out: Path,
    seed: int | None = None,
    rt_priority: int = 0,
    progress: Any = None,
    axes: Sequence[str] | None = None,
    local_args: LocalArgs | None = None,
    plant_io: str = "sim",
    dashboard: str | None = None,
) -> tuple[dict[str, Any], dict[str, dict[str, SimulationResult]]]:
    """Nominal and ``strategies`` on every axis of ``scenario`` (default: all its axes), the
    plant inside each local (``plant_io="sim"``) or a twin per run (``"opcua"``); returns the
    summary and the responses by axis and strategy."""
    sc = load_scenario(scenario)
    axes = tuple(axes_of(sc) if axes is None else axes)
    base = sc.seed if seed is None else seed
    out.mkdir(parents=True, exist_ok=True)

    def one(children: Children, name: str) -> dict[str, Run]:
        return run_axes_one(
            children,
            name,
            scenario=scenario,
            axes=axes,
            duration=duration,
            time_scale=time_scale,
            out=out,
            seed=base,
            network=sc.axes_network,
            rt_priority=rt_priority,
            local_args=local_args,
            plant_io=plant_io,
            dashboard=dashboard,
        )

    runs = run_each(strategies, one, progress)
    summary, results = summarise_axes(runs, sc, axes)
    summary.update(
        plant_io=plant_io,
        axes_network=sc.axes_network,
        seeds={
            a: {"relay": relay_seeds(axes, base, sc.axes_network)[a], "sensor": base + i}
            for i, a in enumerate(axes)
        },
    )
    return summary, results
