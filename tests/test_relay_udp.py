"""The relay over real UDP on loopback: a subprocess ``dualrate relay`` and an echo remote."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from dualrate.runtime.impairment import Impairer, link_impairments
from dualrate.scenarios import load_scenario

LOOPBACK = "127.0.0.1"
CMD = [sys.executable, "-m", "dualrate.cli", "relay"]


@contextmanager
def echo_server() -> Iterator[tuple[str, int]]:
    """A remote stand-in that answers every datagram to its source, on a thread."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.settimeout(0.05)
    stop = threading.Event()

    def serve() -> None:
        deadline = time.monotonic() + 120  # bounded even if the test hangs
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                data, src = sock.recvfrom(65535)
            except TimeoutError:
                continue
            sock.sendto(data, src)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        yield sock.getsockname()
    finally:
        stop.set()
        th.join(2)
        sock.close()


@contextmanager
def relay(remote: tuple[str, int], *extra: str) -> Iterator[tuple[subprocess.Popen[str], int]]:
    """Start ``dualrate relay --listen 127.0.0.1:0``; yields the process and its port."""
    args = [*CMD, "--listen", f"{LOOPBACK}:0", "--to", f"{remote[0]}:{remote[1]}"]
    args += ["--duration", "60", *extra]  # --duration: a safety net, the tests send SIGTERM
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None
        line = p.stdout.readline()
        assert "listening on" in line, p.stderr.read() if p.stderr else line
        port = int(line.split("listening on ")[1].split(",")[0].rsplit(":", 1)[1])
        yield p, port
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)


def terminate(p: subprocess.Popen[str]) -> tuple[int, str]:
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=10)
    return p.returncode, err


def exchange(port: int, n: int, period: float, tag: bytes = b"") -> dict[int, list[float]]:
    """Send ``n`` numbered datagrams every ``period`` s; round trips of the answers by number."""
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.bind((LOOPBACK, 0))
    c.settimeout(0.002)
    sent: dict[int, float] = {}
    rtt: dict[int, list[float]] = {}

    def receive(until: float) -> None:
        while time.monotonic() < until:
            try:
                data = c.recv(65535)
            except TimeoutError:
                continue
            k = int(data.split(b":")[1])
            rtt.setdefault(k, []).append(time.monotonic() - sent[k])

    t0 = time.monotonic()
    for k in range(n):
        receive(t0 + k * period)
        sent[k] = time.monotonic()
        c.sendto(tag + b":%d:" % k + bytes(32), (LOOPBACK, port))
    receive(time.monotonic() + 4 * period + 0.3)  # slack for a loaded machine
    c.close()
    return rtt


def test_paper_relay_losses_delays_and_clean_exit(tmp_path: Path) -> None:
    scale, n, seed = 0.25, 100, 5
    sc = load_scenario("paper")
    nt = sc.config.timing.NT
    log, stats = tmp_path / "log.jsonl", tmp_path / "stats.json"
    with (
        echo_server() as remote,
        relay(
            remote,
            "--seed",
            str(seed),
            "--time-scale",
            str(scale),
            "--log",
            str(log),
            "--stats",
            str(stats),
        ) as (p, port),
    ):
        rtt = exchange(port, n, nt * scale)
        code, err = terminate(p)
    assert code == 0, err
    assert len(err.strip().splitlines()) == 1, err  # the one-line summary
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    lr = [r for r in recs if r["direction"] == "lr"]
    rl = [r for r in recs if r["direction"] == "rl"]
    # lr: one datagram per period, so the losses are exactly the simulator's realisation
    assert [r["seq"] for r in lr] == list(range(n))
    real = sc.realise(seed, n_periods=n)
    np.testing.assert_array_equal([r["action"] == "lost" for r in lr], real.lr_lost)
    # rl: the echo answers every delivered measurement; losses follow the rl stream
    assert len(rl) == n - int(real.lr_lost.sum()), (len(rl), n, int(real.lr_lost.sum()))
    offline = Impairer(link_impairments(sc)["rl"], "rl", seed, time_scale=scale)
    expected = [offline.process(b"x", 0.0)[0].lost for _ in rl]
    assert [r["action"] == "lost" for r in rl] == expected
    # the local got exactly the answers the relay forwarded, and nothing twice
    assert len(rtt) == expected.count(False), (len(rtt), expected.count(False))
    assert all(len(v) == 1 for v in rtt.values())
    assert 0.3 < len(rtt) / n < 0.7  # about 0.7 * 0.7 = 0.49
    # round trips: the law's range [0.04, 0.08] s scaled, plus scheduling slack
    x = np.array([v[0] for v in rtt.values()])
    # (the hold is a hard lower bound; above, a loaded 2-core machine adds scheduling delay,
    # so the upper bound is checked on the 90th percentile, and loosely on the maximum)
    seen = f"round trips min {x.min():.4f} p90 {np.percentile(x, 90):.4f} max {x.max():.4f} s"
    assert x.min() >= 0.04 * scale - 1e-4, seen
    assert np.percentile(x, 90) <= 0.08 * scale + 0.015, seen
    assert x.max() <= 0.08 * scale + 0.05, seen
    # the logged holds match the law's halves
    held = np.array([r["delay_ms"] for r in recs if r["delay_ms"] is not None])
    assert held.min() >= 20.0 and held.max() <= 40.0
    s = json.loads(stats.read_text())
    assert s["decisions"] == len(recs)
    assert s["lr"]["received"] == n and s["lr"]["lost"] == int(real.lr_lost.sum())
    assert s["rl"]["sent"] == len(rtt) and s["pending"] == 0
    assert s["late_ms"]["n"] == s["lr"]["sent"] + s["rl"]["sent"]


def test_several_locals_get_their_own_answers_without_impairment(tmp_path: Path) -> None:
    stats, log = tmp_path / "stats.json", tmp_path / "log.jsonl"
    with (
        echo_server() as remote,
        relay(remote, "--no-impairment", "--stats", str(stats), "--log", str(log)) as (
            p,
            port,
        ),
    ):
        out: dict[bytes, dict[int, list[float]]] = {}

        def client(tag: bytes) -> None:
            out[tag] = exchange(port, 20, 0.01, tag)

        ths = [threading.Thread(target=client, args=(t,)) for t in (b"a", b"b")]
        for th in ths:
            th.start()
        for th in ths:
            th.join(30)
        code, err = terminate(p)
    assert code == 0, err
    for tag in (b"a", b"b"):
        assert sorted(out[tag]) == list(range(20))  # all answered, each exactly once
        assert all(len(v) == 1 for v in out[tag].values())
        assert np.median([v[0] for v in out[tag].values()]) < 0.01  # loopback, no hold
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(recs) == 80 and {(r["action"], r["delay_ms"]) for r in recs} == {("passed", 0.0)}
    assert {r["flow"] for r in recs} == {0, 1}
    s = json.loads(stats.read_text())
    assert len(s["flows"]) == 2 and s["lr"]["lost"] == s["rl"]["lost"] == 0


def test_duplication_and_corruption_reach_the_local(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    with (
        echo_server() as remote,
        relay(
            remote,
            "--time-scale",
            "0.1",
            "--duplicate",
            "50",
            "--corrupt",
            "30",
            "--scenario",
            str(no_loss_scenario(tmp_path)),
            "--log",
            str(log),
        ) as (p, port),
    ):
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c.bind((LOOPBACK, 0))
        c.settimeout(0.01)
        payload = b"z" * 16
        got: list[bytes] = []
        for _ in range(30):
            c.sendto(payload, (LOOPBACK, port))
            end = time.monotonic() + 0.05
            while time.monotonic() < end:
                try:
                    got.append(c.recv(65535))
                except TimeoutError:
                    break
        end = time.monotonic() + 0.5  # the whole window: a loaded machine can pause
        while time.monotonic() < end:
            try:
                got.append(c.recv(65535))
            except TimeoutError:
                continue
        c.close()
        code, err = terminate(p)
    assert code == 0, err
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    rl_sent = [r for r in recs if r["direction"] == "rl"]
    assert len(got) == len(rl_sent), (len(got), len(rl_sent))  # every emission arrived
    assert len(got) > 30  # duplicates on both links
    bad = [g for g in got if g != payload]
    assert bad  # corrupted on either link
    for g in bad:  # one flip per corrupting link: at most two bits in all
        flips = sum(bin(a ^ b).count("1") for a, b in zip(g, payload, strict=True))
        assert 1 <= flips <= 2


def no_loss_scenario(tmp_path: Path) -> Path:
    """The paper scenario with p = 0 on both links."""
    from importlib import resources

    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text()
    text = text.replace("[network.lr]\np = 0.3", "[network.lr]\np = 0.0")
    text = text.replace("[network.rl]\np = 0.3", "[network.rl]\np = 0.0")
    assert text.count("p = 0.0") == 2
    path = tmp_path / "noloss.toml"
    path.write_text(text)
    return path


def run_bad(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CMD, *args], capture_output=True, text=True, timeout=30)


def test_port_in_use_is_one_line_and_exit_2() -> None:
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind((LOOPBACK, 0))
    try:
        port = held.getsockname()[1]
        r = run_bad("--listen", f"{LOOPBACK}:{port}", "--to", f"{LOOPBACK}:9")
    finally:
        held.close()
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"dualrate relay: error: --listen: port: {port} is already in use"
    ]
    assert "Traceback" not in r.stderr


def test_bad_address_via_subprocess_is_one_line_and_exit_2() -> None:
    r = run_bad("--listen", "127.0.0.1", "--to", "127.0.0.1:9")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "dualrate relay: error: --listen: address: '127.0.0.1' is not HOST:PORT"
    ]


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (("--listen", "127.0.0.1:0", "--to", "127.0.0.1:port"), "--to: port"),
        (("--listen", "127.0.0.1:0", "--to", "127.0.0.1:0"), "--to: port"),
        (("--listen", "127.0.0.1:99999", "--to", "127.0.0.1:9"), "--listen: port"),
        (("--listen", "127.0.0.1:0", "--to", "300.1.1.1:9"), "--to: host"),
        (("--listen", ":5000", "--to", "127.0.0.1:9"), "--listen: address"),
        (("--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--scenario", "nope"), "nope: file"),
        (
            ("--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--loss-model", "gilbert-elliott"),
            "--ge: ge",
        ),
        (
            (
                "--listen",
                "127.0.0.1:0",
                "--to",
                "127.0.0.1:9",
                "--loss-model",
                "gilbert-elliott",
                "--ge",
                "0.1,x",
            ),
            "--ge: ge",
        ),
        (("--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--time-scale", "0"), "--time-scale"),
        (
            ("--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--no-impairment", "--reorder", "5"),
            "--no-impairment",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    args: tuple[str, ...], field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same path as the console script, in-process (a subprocess costs seconds here)."""
    from dualrate.cli import main

    assert main(["relay", *args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dualrate relay: error: {field}"), lines


@pytest.mark.skipif(os.name != "posix", reason="signals")
def test_sigint_also_exits_0(tmp_path: Path) -> None:
    stats = tmp_path / "s.json"
    with echo_server() as remote, relay(remote, "--stats", str(stats)) as (p, _port):
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=10)
    assert p.returncode == 0, err
    assert json.loads(stats.read_text())["decisions"] == 0
