"""The paper's experiment (section 5, Table 4) as real processes on loopback.

For each strategy :func:`run_experiment` starts a remote, an impairment relay and a local
as child processes (``python -m dualrate.cli ...``), waits for the local to finish, stops
the others with SIGTERM, and reads their logs. The nominal run is a separate real run with
the relay passing everything through (``--no-impairment``). J1 and J2 are computed with
:func:`dualrate.summary.summarise` on the output rebuilt at the basic period ``t`` from the
local's actuation events (``--fine-log``), the same grid as the simulator's indexes.

With ``plant_io="opcua"`` each run starts a digital twin (``dualrate twin``) first and the
local drives it over OPC UA; the twin is then the plant, and the output is rebuilt from the
twin's own ``t,u,y`` log instead, on the same grid of ``t`` in the twin's scenario time
(:mod:`dualrate.runtime.opcua.twin_log`).
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from dualrate.network.realisation import Realisation
from dualrate.runtime.children import ChildError, Children, _last_line, _read_address
from dualrate.runtime.keys import write_key
from dualrate.scenarios import load_scenario
from dualrate.simulate.result import SimulationResult
from dualrate.summary import summarise

NETWORKED = ("dd-np", "dd-p", "di-p")

T = TypeVar("T")


class Interrupted(KeyboardInterrupt):
    """The experiment was stopped by ``signal`` (``"SIGINT"``, ``"SIGTERM"``); ``runs``
    are the runs that had finished."""

    def __init__(self, signal: str, runs: dict[str, Any]) -> None:
        super().__init__(signal)
        self.signal, self.runs = signal, runs


@dataclass(frozen=True)
class Run:
    """The files of one run."""

    strategy: str
    folder: Path

    def path(self, name: str) -> Path:
        return self.folder / name

    def json(self, name: str) -> dict[str, Any]:
        p = self.path(name)
        return json.loads(p.read_text()) if p.exists() else {}


def run_one(
    children: Children,
    strategy: str,
    *,
    scenario: str,
    duration: float,
    time_scale: float,
    out: Path,
    seed: int | None,
    rt_priority: int,
    dashboard: str | None = None,
    plant_io: str = "sim",
) -> Run:
    """Remote + relay + local for one strategy (and a twin first, with ``plant_io="opcua"``);
    ``nominal`` runs without impairment.

    Each run has a fresh link key, ``out/<strategy>/link.key``. ``seed`` (``None``: the
    scenario's) seeds the relay's impairment and the local's sensor noise, as
    ``simulate --seed`` seeds the network and the sensor. With ``dashboard``
    (``HOST:PORT``) the local serves the live page there, labelled with the strategy.
    """
    folder = out / strategy
    folder.mkdir(parents=True, exist_ok=True)
    run = Run(strategy, folder)
    key_file = run.path("link.key")
    write_key(key_file, force=True)
    common = ["--scenario", scenario, "--time-scale", f"{time_scale:g}"]
    rt = ["--rt-priority", str(rt_priority)]
    plant_args, twin = ["--fine-log", str(run.path("fine.csv"))], None
    if plant_io == "opcua":
        twin_args = ["--listen", "opc.tcp://127.0.0.1:0", "--log", str(run.path("twin.csv"))]
        twin = children.start("twin", ["twin", *common, *rt, *twin_args], run.path("twin.err"))
        url = _read_address("twin", twin, run.path("twin.err"), 60.0)
        plant_args = ["--plant-io", "opcua", "--opcua-url", url]
    remote = children.start(
        "remote",
        [
            "remote",
            *common,
            *rt,
            "--strategy",
            strategy,
            "--listen",
            "127.0.0.1:0",
            "--key-file",
            str(key_file),
            "--stats",
            str(run.path("remote.json")),
        ],
        run.path("remote.err"),
    )
    remote_addr = _read_address("remote", remote, run.path("remote.err"), 30.0)
    relay_args = [
        "relay",
        *common,
        "--listen",
        "127.0.0.1:0",
        "--to",
        remote_addr,
        "--log",
        str(run.path("relay.jsonl")),
        "--stats",
        str(run.path("relay.json")),
    ]
    if strategy == "nominal":
        relay_args.append("--no-impairment")
    seeded = [] if seed is None else ["--seed", str(seed)]
    relay = children.start("relay", [*relay_args, *seeded], run.path("relay.err"))
    relay_addr = _read_address("relay", relay, run.path("relay.err"), 30.0)
    local = children.start(
        "local",
        [
            "local",
            *common,
            *rt,
            "--strategy",
            strategy,
            "--remote",
            relay_addr,
            "--key-file",
            str(key_file),
            "--duration",
            f"{duration:g}",
            "--log",
            str(run.path("log.csv")),
            "--stats",
            str(run.path("local.json")),
            "--trace",
            str(run.path("trace.csv")),
            *plant_args,
            *seeded,
            *([] if dashboard is None else ["--dashboard", dashboard]),
            *([] if dashboard is None else ["--dashboard-label", f"experiment: {strategy}"]),
        ],
        run.path("local.err"),
    )
    try:
        code = local.wait(duration * time_scale + 120.0)
    except subprocess.TimeoutExpired:
        raise ChildError("local did not finish in time") from None
    if code != 0:
        raise ChildError(f"local exited {code}: {_last_line(run.path('local.err'))}")
    for name, p in (("relay", relay), ("remote", remote), ("twin", twin)):
        rc = 0 if p is None else children.stop(p)
        if rc != 0:
            raise ChildError(f"{name} exited {rc}: {_last_line(run.path(name + '.err'))}")
    if twin is not None:
        from dualrate.runtime.opcua.twin_log import fine_log_of_run

        fine_log_of_run(folder, load_scenario(scenario), duration)
    return run


def relay_lr_lost(path: Path) -> dict[int, bool]:
    """``{k: lost}`` of the measurements, from the relay's decision log (lr seq = k)."""
    out: dict[int, bool] = {}
    if not path.exists():
        return out
    with open(path) as f:
        for line in f:
            rec = json.loads(line)
            if rec.get("direction") == "lr" and rec.get("copy", 0) == 0:
                out[int(rec["seq"])] = rec.get("action") == "lost"
    return out


def load_result(run: Run, NT: float) -> SimulationResult:
    """The run's output at the basic period, with its trace (lr losses from the relay log)."""
    data = np.loadtxt(run.path("fine.csv"), delimiter=",", skiprows=1, ndmin=2)
    real = Realisation.read_csv(run.path("trace.csv"))
    lr = relay_lr_lost(run.path("relay.jsonl"))
    if lr:
        lr_lost = np.array([lr.get(k, bool(real.lr_lost[k])) for k in range(len(real))])
        real = Realisation(lr_lost, real.rl_lost, real.tau)
    sources: list[str] = []
    log = run.path("log.csv")
    if log.exists():
        with open(log, newline="") as f:
            sources = [row["source"] for row in csv.DictReader(f)]
    return SimulationResult(
        run.strategy, data[:, 0], data[:, 1], data[:, 2], data[:, 3], tuple(sources), real, NT
    )


def _pct(stats: dict[str, Any], key: str, fields: Sequence[str]) -> dict[str, float | None]:
    d = stats.get(key, {}) or {}
    return {f: d.get(f) for f in fields}


def figures(
    run: Run,
    local: dict[str, Any],
    remote: dict[str, Any],
) -> dict[str, Any]:
    """Packets, lateness and compute time of one run, in the summary's format."""
    plant = remote.get("plants", {}).get(f"{local.get('plant_id')}:{local.get('session')}", {})
    lp = local.get("packets", {})
    return {
        "packets": {
            "sent_lr": lp.get("sent_lr"),
            "recv_lr": plant.get("recv_lr"),
            "sent_rl": plant.get("sent_rl"),
            "recv_rl": lp.get("recv_rl"),
        },
        "lateness_ms": _pct(local, "lateness_ms", ("p50", "p99", "max")),
        "remote_compute_ms": _pct(remote, "compute_ms", ("p50", "p99")),
    }


def summarise_runs(
    runs: dict[str, Run], reference: Any, NT: float
) -> tuple[dict[str, Any], dict[str, SimulationResult]]:
    """The ``summary.json`` content, and the responses it was computed from."""
    results = {name: load_result(run, NT) for name, run in runs.items()}
    n = min(len(r.t) for r in results.values())
    results = {
        name: SimulationResult(
            r.strategy, r.t[:n], r.r[:n], r.y[:n], r.u[:n], r.source, r.realisation, r.NT
        )
        for name, r in results.items()
    }
    idx = summarise(results, reference)
    out: dict[str, Any] = {"transport": "udp", "strategies": {}}
    for name, run in runs.items():
        entry = {k: idx[name][k] for k in ("J1", "J2", "E", "O")}
        entry.update(figures(run, run.json("local.json"), run.json("remote.json")))
        entry["sources"] = run.json("local.json").get("sources")
        if name == "nominal":
            out["nominal"] = entry
        else:
            out["strategies"][name] = entry
    out["samples"] = n
    return out, results


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM to the experiment behaves like Ctrl-C, so that children are shut down."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt("SIGTERM")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_each(
    strategies: Sequence[str], one: Callable[[Children, str], T], progress: Any = None
) -> dict[str, T]:
    """``one(children, name)`` for nominal, then each of ``strategies``, in turn; each run's
    children are stopped after it. A SIGINT or SIGTERM stops them all and raises
    :class:`Interrupted` with the runs that had finished."""
    runs: dict[str, T] = {}
    children = Children()
    with _terminate_as_interrupt():
        try:
            for name in ["nominal", *[s for s in strategies if s != "nominal"]]:
                runs[name] = one(children, name)
                children.stop_all()
                if progress is not None:
                    progress.update(1)
        except KeyboardInterrupt as exc:
            children.stop_all()
            raise Interrupted(str(exc.args[0]) if exc.args else "SIGINT", runs) from None
        finally:
            children.stop_all()
    return runs


def run_experiment(
    strategies: Sequence[str],
    *,
    scenario: str,
    duration: float,
    time_scale: float,
    out: Path,
    seed: int | None = None,
    rt_priority: int = 0,
    progress: Any = None,
    dashboard: str | None = None,
    plant_io: str = "sim",
) -> tuple[dict[str, Any], dict[str, SimulationResult]]:
    """Run nominal and ``strategies``; returns the summary and the responses. ``dashboard``:
    ``HOST:PORT`` where each run's local serves the live page in turn; ``plant_io``:
    ``"sim"`` (the plant inside the local) or ``"opcua"`` (a twin per run). A SIGINT or
    SIGTERM raises :class:`Interrupted` with the runs that had finished."""
    out.mkdir(parents=True, exist_ok=True)

    def one(children: Children, name: str) -> Run:
        return run_one(
            children, name, scenario=scenario, duration=duration, time_scale=time_scale,
            out=out, seed=seed, rt_priority=rt_priority, dashboard=dashboard, plant_io=plant_io,
        )  # fmt: skip

    runs = run_each(strategies, one, progress)
    sc = load_scenario(scenario)
    summary, results = summarise_runs(runs, sc.reference, sc.config.timing.NT)
    return {"plant_io": plant_io, **summary}, results
