"""Two hosts: the remote and the local in two network namespaces joined by a veth pair, as the
paper's two computers joined by a cable (only the namespaces' own addresses are used).

Skipped with the reason when namespaces cannot be made (not root, no ``ip``, a kernel
without them). The namespaces are deleted by the fixture's finalizer, whatever happened.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

import rt

REMOTE_ADDR, LOCAL_ADDR = "10.213.0.1", "10.213.0.2"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


@pytest.fixture
def two_hosts() -> Iterator[tuple[str, str]]:
    """``(remote namespace, local namespace)``, joined by a veth pair with a /24 each."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to make network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (`ip netns add`)")
    tag = f"{os.getpid() % 100000}"
    ns_r, ns_l = f"dualrate-r{tag}", f"dualrate-l{tag}"
    made: list[str] = []
    try:
        try:
            for ns in (ns_r, ns_l):
                _ip("netns", "add", ns)
                made.append(ns)
            _ip("link", "add", f"drr{tag}", "netns", ns_r, "type", "veth",
                "peer", "name", f"drl{tag}", "netns", ns_l)  # fmt: skip
            for ns, dev, addr in (
                (ns_r, f"drr{tag}", REMOTE_ADDR),
                (ns_l, f"drl{tag}", LOCAL_ADDR),
            ):
                _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except subprocess.CalledProcessError as exc:
            pytest.skip(f"cannot make network namespaces here: {exc.stderr.strip()}")
        yield ns_r, ns_l
    finally:
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


def in_ns(ns: str, args: list[str]) -> list[str]:
    return ["ip", "netns", "exec", ns, *rt.CLI, *args]


@rt.realtime
def test_remote_and_local_on_two_hosts(tmp_path: Path, two_hosts: tuple[str, str]) -> None:
    """DI-P over the veth pair, no relay: every measurement goes out and arrives (a veth
    loses nothing), the remote answers, and each side's counts agree with the other's."""
    ns_r, ns_l = two_hosts
    key = tmp_path / "link.key"
    key.write_text(os.urandom(32).hex())
    remote = subprocess.Popen(
        in_ns(ns_r, ["remote", "--listen", f"{REMOTE_ADDR}:0", "--key-file", str(key),
                     "--time-scale", str(rt.SCALE), "--stats", str(tmp_path / "r.json")]),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        addr = rt.address(remote)
        assert addr.startswith(f"{REMOTE_ADDR}:")
        args = rt.local_args(tmp_path, addr, 4.0, key=key)
        res = subprocess.run(in_ns(ns_l, args), capture_output=True, text=True, timeout=120)
        time.sleep(1.0)  # the remote reads what is still queued before it is stopped
        remote.send_signal(signal.SIGTERM)
        assert remote.wait(20) == 0
    finally:
        if remote.poll() is None:
            remote.kill()
            remote.wait(5)
        for f in (remote.stdout, remote.stderr):
            if f is not None:
                f.close()
    assert res.returncode == 0, res.stderr
    ls = json.loads((tmp_path / "l.json").read_text())
    rs = json.loads((tmp_path / "r.json").read_text())
    assert ls["remote"] == addr and not ls["insecure"]
    assert ls["packets"]["sent_lr"] == ls["periods"] == 20 and ls["packets"]["send_errors"] == 0
    assert ls["packets"]["recv_rl"] > 0
    assert rs["received"] == rs["accepted"] == ls["packets"]["sent_lr"]
    # answers the remote sent after the local had closed are not counted by the local
    assert 0 < ls["received"] <= rs["packets"]["sent_rl"]
    print(f"two hosts: lateness {ls['lateness_ms']}, tau {ls['tau_ms']}, io {ls['io']}")
