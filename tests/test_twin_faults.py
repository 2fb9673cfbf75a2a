"""The plant side fails mid-run: the twin is killed and comes back 2 s later on its port."""

from __future__ import annotations

import csv
import json
import math
import signal
import time
from pathlib import Path

import rt
from dualrate.scenarios import load_scenario


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@rt.realtime
def test_killing_the_twin_for_2_s_is_a_counted_fault_and_the_run_ends_with_exit_0(
    tmp_path: Path,
) -> None:
    """``local --plant-io opcua --fail-safe zero`` against a twin that is SIGKILLed mid-run
    and restarted on the same port 2 s (wall) later: the local ends with exit 0 and a log row
    for every period; its stats count the faults by kind (at least one), and its stderr has
    one entry line per counted fault and one exit line per ``leave`` of
    ``plant_fault_changes``, the last change being a ``leave``; the writes reach the new
    twin (its log has rows), and the first of them is the fail-safe 0."""
    # 20 s of wall time: a loaded machine can take several seconds to start the new twin,
    # and the reconnection's backoff reaches 2 s between attempts
    scale, duration = 0.5, 40.0
    sc = load_scenario("experiment")
    tm = sc.config.timing
    n_periods = math.ceil(tm.steps(duration) / tm.steps_per_period)
    first, second = tmp_path / "twin1.csv", tmp_path / "twin2.csv"

    def twin_args(url: str, log: Path) -> list[str]:
        return ["twin", "--listen", url, "--time-scale", str(scale), "--log", str(log)]

    with rt.Processes() as procs, rt.remote_thread(None, scale=scale) as (_, _, addr):
        twin = procs.start(twin_args("opc.tcp://127.0.0.1:0", first))
        url = rt.address(twin)
        args = rt.local_args(tmp_path, f"{addr[0]}:{addr[1]}", duration, scale=scale)
        io = ["--plant-io", "opcua", "--opcua-url", url, "--fail-safe", "zero"]
        local = procs.start([*args, *io])
        rt.wait_for(lambda: len(_rows(first)) >= 20)  # the loop drives the twin
        twin.send_signal(signal.SIGKILL)
        twin.wait(10)
        killed = time.monotonic()
        time.sleep(2.0)
        assert local.poll() is None, "the local did not outlive the twin"
        twin2 = procs.start(twin_args(url, second))
        assert rt.address(twin2) == url
        out, err = local.communicate(timeout=120)
        assert local.returncode == 0, err
        assert rt.stop(twin2) == 0
    stats = json.loads((tmp_path / "l.json").read_text())
    faults, changes = stats["plant_faults"], stats["plant_fault_changes"]
    lines = err.splitlines()
    entries = [ln for ln in lines if ": plant fault at " in ln]
    exits = [ln for ln in lines if ": plant back " in ln]
    print(f"faults {faults}, {len(changes)} changes, {stats['plant_reconnect_attempts']} attempts")
    assert sum(faults.values()) >= 1
    assert len(entries) == sum(faults.values()) == sum(c["change"] == "enter" for c in changes)
    assert len(exits) == sum(c["change"] == "leave" for c in changes) >= 1
    assert changes[-1]["change"] == "leave"
    assert "Traceback" not in err
    rows = _rows(second)
    assert rows and float(rows[0]["u"]) == 0.0
    assert float(rows[0]["wall"]) > killed + 2.0
    assert len(_rows(tmp_path / "l.csv")) == n_periods
