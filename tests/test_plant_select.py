"""``dualrate local --plant-io``: the choice of driver, its mistakes (one line, exit 2), the
example driver and a faulty one running the loop."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import subprocess
import sys
import types
from pathlib import Path

import pytest

import rt
from dualrate.cli import main
from dualrate.errors import InputError
from dualrate.runtime.netaddr import free_port
from dualrate.runtime.plant_guard import direct
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.runtime.plant_select import deadline, guarded_plant, load_driver, plant_config
from dualrate.runtime.plant_worker import WorkerThread
from dualrate.scenarios import load_scenario
from dualrate.scenarios.loader import resources
from dualrate.scenarios.plant_io import PlantIOConfig

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SC = load_scenario("experiment")


def test_the_command_line_overrides_the_table() -> None:
    table = PlantIOConfig("opcua", url="opc.tcp://a:1", fail_safe="zero", timeout=0.5)
    cfg = plant_config(table, url="opc.tcp://b:2", certificate="c.pem", private_key="k.pem")
    assert (cfg.kind, cfg.url, cfg.fail_safe) == ("opcua", "opc.tcp://b:2", "zero")
    assert cfg.timeout == 0.5
    assert (cfg.certificate, cfg.private_key) == ("c.pem", "k.pem")
    assert plant_config(table, plant_io="sim", fail_safe="hold").kind == "sim"
    assert plant_config(table) == table


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"plant_io": "modbus"}, "--plant-io: plant_io"),
        ({"plant_io": "python"}, "--plant-io: plant_io"),
        ({"plant_io": "python:nocolon"}, "--plant-io: plant_io"),
        ({"plant_io": "sim:x"}, "--plant-io: plant_io"),
        ({"url": "http://x:1"}, "--opcua-url: url"),
        ({"certificate": "c.pem"}, "--opcua-cert: certificate"),
    ],
)
def test_bad_choices_name_the_option(kw: dict[str, str], field: str) -> None:
    with pytest.raises(InputError, match=f"^{field}: "):
        plant_config(PlantIOConfig(), **kw)


def test_default_deadline_is_T_in_wall_time_and_timeout_overrides() -> None:
    assert deadline(SC, PlantIOConfig(), 0.25) == pytest.approx(0.025)
    assert deadline(SC, PlantIOConfig(timeout=0.3), 0.25) == 0.3


def test_sim_runs_on_the_loop_thread_and_a_plug_in_on_a_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    g = guarded_plant(SC, PlantIOConfig(), time_scale=1.0, mono=lambda: 0.0)
    assert isinstance(g.plant, SimulatedPlant) and g.runner is direct
    assert g.deadline == math.inf  # a preemption of the process is no fault of the plant
    monkeypatch.chdir(EXAMPLES)
    cfg = PlantIOConfig("python", target="daq_driver:DaqDriver")
    g = guarded_plant(SC, cfg, time_scale=1.0, mono=lambda: 0.0)
    assert type(g.plant).__name__ == "DaqDriver" and isinstance(g.runner, WorkerThread)
    assert g.read(0.0) == (0.0, ())


def test_the_plug_in_is_built_from_the_scenario(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "rig_built.py").write_text(
        "class Rig:\n"
        "    def __init__(self, scenario):\n"
        "        self.name = scenario.name\n"
        "    def read(self, now):\n        return 0.0, ()\n"
        "    def write(self, u, now):\n        pass\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert load_driver("rig_built:Rig", SC).name == "experiment"  # type: ignore[attr-defined]


BAD_DRIVERS = {
    "missing module": ("no_such_rig_module:Rig", "", "cannot import module"),
    "missing class": ("rig_a:Nope", "class Rig: pass\n", "has no class 'Nope'"),
    "no write": (
        "rig_b:Rig",
        "class Rig:\n    def __init__(self, sc): pass\n    def read(self, now): return 0.0, ()\n",
        "has no method write",
    ),
    "no read": ("rig_c:Rig", "class Rig:\n    def __init__(self, sc): pass\n", "no method read"),
    "constructor fails": (
        "rig_d:Rig",
        "class Rig:\n    def __init__(self, sc): raise OSError('no card')\n",
        "Rig(scenario) failed: OSError: no card",
    ),
    "module fails": ("rig_e:Rig", "raise RuntimeError('boom')\n", "failed: RuntimeError: boom"),
    "open fails": (
        "rig_f:Rig",
        "from dualrate.runtime.plant_io import PlantIOError\n"
        "class Rig:\n    def __init__(self, sc): pass\n"
        "    def read(self, now): return 0.0, ()\n    def write(self, u, now): pass\n"
        "    def open(self): raise PlantIOError('disconnected', 'no answer on /dev/ttyUSB0')\n",
        "cannot reach the plant: disconnected: no answer on /dev/ttyUSB0",
    ),
}


@pytest.mark.parametrize("case", list(BAD_DRIVERS))
def test_a_bad_driver_is_one_line_and_exit_2(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    target, source, reason = BAD_DRIVERS[case]
    if source:
        (tmp_path / f"{target.partition(':')[0]}.py").write_text(source)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    args = rt.local_args(tmp_path, f"127.0.0.1:{free_port()}", 1.0)
    assert main([*args, "--plant-io", f"python:{target}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"error: --plant-io: python:{target}: " in err, err
    assert reason in err
    assert not (tmp_path / "l.csv").exists()


def test_opcua_without_a_url_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = rt.local_args(tmp_path, f"127.0.0.1:{free_port()}", 1.0)
    assert main([*args, "--plant-io", "opcua"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--opcua-url: url: required" in err


@pytest.mark.parametrize("plant_io", ["opcua", "python:daq_driver:DaqDriver"])
def test_a_fine_log_of_a_plant_that_is_not_simulated_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], plant_io: str
) -> None:
    """``--fine-log`` is the simulated plant's response at the basic period: with a real plant
    it would be the model's, written as the plant's. Refused before anything is written."""
    args = rt.local_args(tmp_path, f"127.0.0.1:{free_port()}", 1.0)
    fine = ["--fine-log", str(tmp_path / "fine.csv"), "--opcua-url", "opc.tcp://127.0.0.1:9"]
    assert main([*args, "--plant-io", plant_io, *fine]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "error: --fine-log: plant_io: the fine log is the simulated plant's" in err, err
    assert not (tmp_path / "l.csv").exists() and not (tmp_path / "fine.csv").exists()


@pytest.mark.skipif(
    importlib.util.find_spec("dualrate.runtime.opcua") is None,
    reason="the OPC UA client (dualrate.runtime.opcua) is not in this tree yet",
)
def test_an_opcua_server_gone_at_start_up_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = rt.local_args(tmp_path, f"127.0.0.1:{free_port()}", 1.0)
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    assert main([*args, "--plant-io", "opcua", "--opcua-url", url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert f"--plant-io: {url}: cannot reach the plant" in err[-1]
    assert "Traceback" not in "\n".join(err)


def run_local(
    tmp_path: Path, cwd: Path, duration: float, extra: list[str]
) -> tuple[subprocess.CompletedProcess[str], dict, list[dict[str, str]]]:
    """A remote process and ``local`` run from ``cwd``; the local's result, stats and log."""
    with rt.Processes() as procs:
        remote = procs.start(
            ["remote", "--listen", "127.0.0.1:0", "--insecure", "--time-scale", str(rt.SCALE)]
        )
        args = rt.local_args(tmp_path, rt.address(remote), duration)
        res = subprocess.run(
            [*rt.CLI, *args, *extra], capture_output=True, text=True, timeout=120, cwd=cwd
        )
        assert rt.stop(remote) == 0
    assert res.returncode == 0, res.stderr
    stats = json.loads((tmp_path / "l.json").read_text())
    with open(tmp_path / "l.csv") as f:
        log = list(csv.DictReader(f))
    return res, stats, log


def with_timeout(tmp_path: Path, timeout: float) -> Path:
    """The ``experiment`` scenario with ``[plant_io] timeout``."""
    path = tmp_path / "s.toml"
    text = (resources.files("dualrate.scenarios") / "experiment.toml").read_text()
    path.write_text(text + f"\n[plant_io]\ntimeout = {timeout}\n")
    return path


@rt.realtime
def test_the_example_driver_runs_the_loop(tmp_path: Path) -> None:
    """examples/daq_driver.py, loaded by ``--plant-io python:...``: every period measured,
    the remote answers, the cart follows the reference (0.05 m steps)."""
    scenario = with_timeout(tmp_path, 1.0)  # wall s: the driver is well in time, under any load
    extra = ["--plant-io", "python:daq_driver:DaqDriver", "--scenario", str(scenario)]
    res, st, log = run_local(tmp_path, EXAMPLES, 4.0, extra)
    assert st["plant_io"] == "python" and sum(st["plant_faults"].values()) == 0
    assert st["packets"]["sent_lr"] == st["periods"] == len(log) == 20
    assert st["packets"]["recv_rl"] > 0
    assert st["io"]["read_ms"]["n"] == 21 and st["io"]["write_ms"]["n"] > 40
    assert max(abs(float(r["y"])) for r in log) > 0.01
    print(f"daq_driver: io {st['io']}, lateness {st['lateness_ms']}")


FLAKY = '''
import time
from dualrate.runtime.plant_io import PlantIOError, SimulatedPlant


class Flaky:
    """The scenario's plant, failing on schedule (counted in calls that reach it)."""

    def __init__(self, scenario):
        self.sim = SimulatedPlant(scenario.plant())
        self.reads = self.writes = 0

    def read(self, now):
        self.reads += 1
        if self.reads == 5:
            raise PlantIOError("status", "BadSensorFailure")
        if self.reads == 9:
            return float("nan"), ()
        if self.reads == 13:
            time.sleep(2.0)  # hangs far past the deadline: the loop must not wait
            return 0.0, ()
        return self.sim.read(now)[0], ()

    def write(self, u, now):
        self.writes += 1
        if self.writes == 30:
            raise OSError("bus error")
        self.sim.write(u, now)
'''


@rt.realtime
@pytest.mark.parametrize("fail_safe", ["hold", "zero"])
def test_a_faulty_driver_never_stops_the_loop(tmp_path: Path, fail_safe: str) -> None:
    """Faults on schedule (bad status, a NaN, a hang, an exception): exit 0, every period in
    the log, each fault counted by kind and logged on entry and exit, and the periods without
    a reading sent no measurement."""
    (tmp_path / "flaky_rig.py").write_text(FLAKY)
    scenario = with_timeout(tmp_path, 0.2)  # wall s: only the hang trips it
    extra = ["--plant-io", "python:flaky_rig:Flaky", "--scenario", str(scenario)]
    res, st, log = run_local(tmp_path, tmp_path, 8.0, [*extra, "--fail-safe", fail_safe])
    faults = st["plant_faults"]
    assert faults["status"] >= 1 and faults["error"] >= 2 and faults["timeout"] >= 1
    lines = res.stderr.splitlines()
    enters = [s for s in lines if "plant fault" in s]
    leaves = [s for s in lines if "plant back" in s]
    assert len(enters) == sum(faults.values()) == len(leaves)
    changes = st["plant_fault_changes"]
    assert [c["change"] for c in changes] == ["enter", "leave"] * len(enters)
    assert all(f"fail-safe '{fail_safe}'" in s for s in enters)
    assert "Traceback" not in res.stderr
    assert st["periods"] == len(log) == 40
    missing = sum(1 for r in log if r["y"] == "nan")
    assert missing == st["measurements_missing"] > 0
    assert st["packets"]["sent_lr"] + missing == st["periods"]
    assert st["packets"]["recv_rl"] > 0


def test_opcua_builds_the_client_by_its_path_with_the_table_and_the_deadline(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``--plant-io opcua`` imports ``dualrate.runtime.opcua.client.OpcUaPlant`` when it is
    asked for, and builds it with the merged table, the sensing and the deadline (a stand-in
    module here, so that this holds whether or not the client is in the tree)."""
    made: list[tuple[PlantIOConfig, str, float]] = []

    class FakeClient:
        def __init__(self, config: PlantIOConfig, *, measures: str, timeout: float) -> None:
            made.append((config, measures, timeout))

        def open(self) -> None:
            pass

        def read(self, now: float) -> tuple[float, tuple[float, ...]]:
            return 0.0, ()

        def write(self, u: float, now: float) -> None:
            pass

    package, client = types.ModuleType("dualrate.runtime.opcua"), types.ModuleType("client")
    client.OpcUaPlant = FakeClient  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "dualrate.runtime.opcua", package)
    monkeypatch.setitem(sys.modules, "dualrate.runtime.opcua.client", client)
    cfg = plant_config(PlantIOConfig(fail_safe="zero"), plant_io="opcua", url="opc.tcp://h:4840")
    g = guarded_plant(SC, cfg, time_scale=0.5, mono=lambda: 0.0)
    assert made == [(cfg, "output", 0.05)]
    assert g.deadline == 0.05 and g.fail_safe == "zero" and g.runner is direct
