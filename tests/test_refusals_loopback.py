"""Peers that refuse a mismatch, as processes on loopback: each case ends the local with one
stderr line naming the cause and exit 2, its log and stats written, in the period the refusal
arrived in (from the log's period count, not the wall clock; when it arrives depends on how
soon a loaded machine lets the remote answer: the 2 NT from the refused measurement are
asserted exactly in memory, ``test_refusals.py``); keygen and the key file's mode.
"""

from __future__ import annotations

import csv
import json
import os
import time
from importlib import resources
from pathlib import Path

import rt
from dualrate.runtime.keys import write_key
from dualrate.runtime.remote_session import LIVE_MIN_S, LIVE_PERIODS


def log_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def refused_in_two_periods(tmp: Path, name: str, reason: str, err: str) -> dict:
    """The local ``name`` ended on ``reason``: one stderr line, its log and stats written,
    no period begun after the one the refusal arrived in."""
    assert err.splitlines() == [f"dualrate local: {reason}"], err
    st = json.loads((tmp / f"{name}.json").read_text())
    ref = st["refusal"]
    assert ref["reason"] == reason and ref["arrived_k"] >= ref["k"]
    rows = log_rows(tmp / f"{name}.csv")
    assert len(rows) == st["periods"] >= 1
    assert int(rows[-1]["k"]) == ref["arrived_k"]
    print(f"{reason}: refused measurement k={ref['k']}, the refusal arrived in {ref['arrived_k']}")
    return st


def scenario_with_H(tmp: Path, H: int) -> str:
    text = (resources.files("dualrate.scenarios") / "experiment.toml").read_text()
    assert "\nM = 3\n" in text
    path = tmp / f"h{H}.toml"
    path.write_text(text.replace("\nM = 3\n", f"\nM = 3\nH = {H}\n"))
    return str(path)


@rt.realtime
def test_a_remote_with_another_H_is_refused_by_name(tmp_path: Path) -> None:
    key_file = tmp_path / "k"
    key = write_key(key_file)
    with rt.remote_thread(key, scenario=scenario_with_H(tmp_path, 8)) as (srv, _, (host, port)):
        p = rt.run(rt.local_args(tmp_path, f"{host}:{port}", 20.0, key=key_file))
        rs = srv.session.stats()
    assert p.returncode == 2
    refused_in_two_periods(tmp_path, "l", "remote refuses: H: remote 8, local 3", p.stderr)
    assert rs["plants"] == {} and rs["refused"]["mismatch"] >= 1


@rt.realtime
def test_a_remote_with_another_strategy_is_refused_by_name(tmp_path: Path) -> None:
    key_file = tmp_path / "k"
    key = write_key(key_file)
    with rt.remote_thread(key, strategy="dd-p") as (_, _, (host, port)):
        p = rt.run(rt.local_args(tmp_path, f"{host}:{port}", 20.0, key=key_file))
    assert p.returncode == 2
    reason = "remote refuses: strategy: remote dd-p, local di-p"
    refused_in_two_periods(tmp_path, "l", reason, p.stderr)


@rt.realtime
def test_a_second_local_on_a_live_plant_id_is_refused_and_the_first_runs_on(
    tmp_path: Path,
) -> None:
    """L2 starts while L1 runs on plant id 1: L2 is refused (exit 2, one line), L1 is obeyed
    to its end. L3, started after L1 stopped (and its plant id is no longer live), takes the
    plant id."""
    key_file = tmp_path / "k"
    key = write_key(key_file)
    with rt.Processes() as procs, rt.remote_thread(key) as (srv, _, (host, port)):
        remote = f"{host}:{port}"
        l1 = procs.start(rt.local_args(tmp_path, remote, 20.0, key=key_file, name="l1"))
        rt.wait_for(lambda: rt.answered(srv, 2))
        p2 = rt.run(rt.local_args(tmp_path, remote, 20.0, key=key_file, name="l2"))
        _, err1 = l1.communicate(timeout=120)
        st1 = json.loads((tmp_path / "l1.json").read_text())
        obeyed = srv.session.stats()["plants"][f"1:{st1['session']}"]["recv_lr"]
        # L1 stopped; its plant id is free once it is not live (docs/safety.md, Sessions)
        last = srv.session.plants[(1, st1["session"])].last_seen
        live = max(LIVE_PERIODS * srv.session.period, LIVE_MIN_S)
        time.sleep(max(0.0, last + live - time.monotonic()))
        p3 = rt.run(rt.local_args(tmp_path, remote, 2.0, key=key_file, name="l3"))
        rs = srv.session.stats()
    assert p2.returncode == 2
    reason = "remote refuses: plant id 1 is owned by another session"
    st2 = refused_in_two_periods(tmp_path, "l2", reason, p2.stderr)
    assert st2["session"] != st1["session"]
    assert l1.returncode == 0 and "refuses" not in err1, err1
    assert st1["refusal"] is None and st1["sessions"] == 1 and st1["periods"] == 100
    assert obeyed == st1["packets"]["sent_lr"]  # every measurement of L1 was obeyed
    assert p3.returncode == 0, p3.stderr
    st3 = json.loads((tmp_path / "l3.json").read_text())
    assert st3["refusal"] is None and st3["remote_answered"]
    assert rs["refused"]["owned"] >= 1 and rs["rejected"]["owned"] >= 1


@rt.realtime
def test_a_wrong_key_is_named_by_both_processes(tmp_path: Path) -> None:
    write_key(tmp_path / "a")
    write_key(tmp_path / "b")
    stats = tmp_path / "remote.json"
    with rt.Processes() as procs:
        remote = procs.start(
            [
                "remote",
                "--listen",
                "127.0.0.1:0",
                "--key-file",
                str(tmp_path / "a"),
                "--time-scale",
                str(rt.SCALE),
                "--stats",
                str(stats),
            ]
        )
        addr = rt.address(remote)
        p = rt.run(rt.local_args(tmp_path, addr, 20.0, key=tmp_path / "b"))
        rt.stop(remote)
        assert remote.stderr is not None
        remote_err = remote.stderr.read()
    assert p.returncode == 2
    reason = "remote refuses: authentication failed on 1 datagram: wrong key?"
    refused_in_two_periods(tmp_path, "l", reason, p.stderr)
    rs = json.loads(stats.read_text())
    n = rs["authentication_failed"]
    assert n == rs["rejected"]["tag"] >= 1 and rs["accepted"] == 0
    assert f"dualrate remote: authentication failed on {n} datagrams: wrong key?" in (
        remote_err.splitlines()
    ), remote_err


@rt.realtime
def test_keygen_writes_a_private_key_and_will_not_overwrite(tmp_path: Path) -> None:
    key = tmp_path / "link.key"
    p = rt.run(["keygen", str(key)])
    assert p.returncode == 0, p.stderr
    assert key.stat().st_mode & 0o777 == 0o600
    text = key.read_text()
    assert len(text.strip()) == 64 and int(text, 16) >= 0  # the format --key-file reads
    again = rt.run(["keygen", str(key)])
    assert again.returncode == 2 and key.read_text() == text
    assert again.stderr.splitlines() == [
        f"dualrate keygen: error: {key}: file: exists; give --force to replace it"
    ]
    os.chmod(key, 0o644)
    forced = rt.run(["keygen", "--force", str(key)])
    assert forced.returncode == 0 and key.read_text() != text
    assert key.stat().st_mode & 0o777 == 0o600


@rt.realtime
def test_a_key_file_readable_by_others_is_warned_about(tmp_path: Path) -> None:
    key = tmp_path / "k"
    write_key(key)
    os.chmod(key, 0o644)
    warning = f"WARNING: key file {key} is readable by others (mode 0644); chmod 600 {key}"
    for args in (
        ["remote", "--listen", "127.0.0.1:0", "--key-file", str(key), "--max-wall", "0.01"],
        ["local", "--remote", "127.0.0.1:0", "--key-file", str(key), "--duration", "1",
         "--log", str(tmp_path / "l.csv"), "--stats", str(tmp_path / "l.json")],
    ):  # fmt: skip
        p = rt.run(args)
        assert p.stderr.splitlines()[0] == warning, p.stderr


@rt.realtime
def test_the_experiments_nominal_run_logs_no_fallback(tmp_path: Path) -> None:
    """The experiment's nominal run: remote and local ``nominal`` through a relay with
    ``--no-impairment``. A period enters the fallback only after a period whose packet never
    came (a loaded machine); none did here in a clean run."""
    key_file = tmp_path / "k"
    key = write_key(key_file)
    with rt.Processes() as procs, rt.remote_thread(key, strategy="nominal") as (_, _, addr):
        relay = procs.start(
            ["relay", "--listen", "127.0.0.1:0", "--to", f"{addr[0]}:{addr[1]}"]
            + ["--no-impairment", "--time-scale", str(rt.SCALE)]
        )
        relay_addr = rt.address(relay)
        p = rt.run(rt.local_args(tmp_path, relay_addr, 10.0, key=key_file, strategy="nominal"))
        rt.stop(relay)
    assert p.returncode == 0, p.stderr
    st = json.loads((tmp_path / "l.json").read_text())
    rows = log_rows(tmp_path / "l.csv")
    missing = {int(r["k"]) for r in rows if r["rl_lost"] == "1"}
    entered = {c["k"] for c in st["fallback_changes"] if c["change"] == "enter"}
    assert {k - 1 for k in entered} <= missing, (entered, missing)
    if not missing:
        assert st["applied"]["fallback"] == 0 and st["fallback_changes"] == []
        assert "fallback" not in p.stderr, p.stderr
        # held: each period start, and the tick at T of a period whose packet came later
        after_tick = sum(1 for r in rows if float(r["tau"]) > 0.1)
        assert st["applied"]["held"] == st["periods"] + after_tick
        assert st["periods"] == 50
    print(f"nominal over the relay: {len(missing)} periods without their packet")
