"""How late the relay sends a held datagram, against asyncio's timers in the same process.

The relay holds every datagram until a ``time.monotonic`` deadline. This benchmark feeds a
``dualrate relay`` subprocess (paper scenario, an echo remote on a thread) and reads the
lateness of its sends from its ``--stats``; then, as the
baseline, it measures ``loop.call_at`` (asyncio) and ``time.sleep`` waking for the same kind
of deadlines. Figures in ms: mean, median, 99th percentile, maximum; the ratio is the
baseline's mean (median) lateness over the relay's.
On a loaded machine the tails (p99, max) are the machine's scheduling, not the loop's.
"""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

N = 300
PERIOD = 0.01  # s between datagrams
HOLD = 0.03  # s, for the baselines (the relay draws 20-40 ms each way)


def summary(late_ms: list[float]) -> dict[str, float]:
    x = np.array(late_ms)
    return {
        "mean": float(x.mean()),
        "p50": float(np.median(x)),
        "p99": float(np.percentile(x, 99)),
        "max": float(x.max()),
    }


def relay_lateness() -> dict[str, float]:
    """A ``dualrate relay`` subprocess (paper scenario: holds of 20-40 ms each way)."""
    echo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    echo.bind(("127.0.0.1", 0))
    echo.settimeout(0.05)
    stop = threading.Event()

    def serve() -> None:
        end = time.monotonic() + 60
        while not stop.is_set() and time.monotonic() < end:
            try:
                d, a = echo.recvfrom(2048)
            except TimeoutError:
                continue
            echo.sendto(d, a)

    th = threading.Thread(target=serve)
    th.start()
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "stats.json"
        remote = f"127.0.0.1:{echo.getsockname()[1]}"
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "dualrate.cli",
                "relay",
                "--listen",
                "127.0.0.1:0",
                "--to",
                remote,
                "--stats",
                str(stats),
                "--duration",
                "60",
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert p.stdout is not None
        line = p.stdout.readline()
        port = int(line.split("listening on ")[1].split(",")[0].rsplit(":", 1)[1])
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        for k in range(N):
            time.sleep(max(0.0, t0 + k * PERIOD - time.monotonic()))
            c.sendto(b"x" * 32, ("127.0.0.1", port))
        time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        p.wait(10)
        lt = json.loads(stats.read_text())["late_ms"]
    stop.set()
    th.join(5)
    echo.close()
    c.close()
    return {"mean": lt["mean"], "p50": lt["p50"], "p99": lt["p99"], "max": lt["max"], "n": lt["n"]}


def asyncio_lateness() -> dict[str, float]:
    late: list[float] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        done = loop.create_future()
        t0 = time.monotonic()
        left = [N]

        def fire(deadline: float) -> None:
            late.append((time.monotonic() - deadline) * 1e3)
            left[0] -= 1
            if not left[0]:
                done.set_result(None)

        for k in range(N):
            # asyncio's clock is time.monotonic on Linux
            loop.call_at(t0 + 0.05 + k * PERIOD + HOLD, fire, t0 + 0.05 + k * PERIOD + HOLD)
        await done

    asyncio.run(main())
    return summary(late)


def sleep_lateness() -> dict[str, float]:
    late = []
    t0 = time.monotonic() + 0.05
    for k in range(N):
        d = t0 + k * PERIOD + 0.37e-3 * (k % 7)
        time.sleep(max(0.0, d - time.monotonic()))
        late.append((time.monotonic() - d) * 1e3)
    return summary(late)


def main() -> None:
    t = time.perf_counter()
    rows = {
        "relay (select + spin)": relay_lateness(),
        "asyncio call_at": asyncio_lateness(),
        "time.sleep to deadline": sleep_lateness(),
    }
    print(f"send lateness, ms ({N} deadlines, {PERIOD * 1e3:g} ms apart)")
    print(f"{'':<24}{'mean':>9}{'p50':>9}{'p99':>9}{'max':>9}")
    for name, r in rows.items():
        print(f"{name:<24}" + "".join(f"{r[c]:>9.3f}" for c in ("mean", "p50", "p99", "max")))
    base = rows["relay (select + spin)"]["mean"]
    for name in ("asyncio call_at", "time.sleep to deadline"):
        print(f"mean lateness ratio {name} / relay: {rows[name]['mean'] / base:.1f}")
        med = rows[name]["p50"] / rows["relay (select + spin)"]["p50"]
        print(f"median lateness ratio {name} / relay: {med:.1f}")
    print(f"relay sends measured: {rows['relay (select + spin)']['n']:g}")
    print(f"(took {time.perf_counter() - t:.1f} s; load average {statistics.mean(load()):.2f})")


def load() -> list[float]:
    import os

    return list(os.getloadavg())


if __name__ == "__main__":
    main()
