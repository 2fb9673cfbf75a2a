"""The dashboard in a real browser (headless Chromium driven by selenium) on live runs.

``local --dashboard`` runs against a remote (a thread here) through an impairment relay, so
that the page has losses, delays and refusals to show. While the run goes on, two screenshots
3 s apart must differ and the page's period counter must grow; once the run is over (the
local holds the page), every counter the page shows must equal ``/api/state``'s. A second
test follows ``experiment --dashboard`` over HTTP: each run serves the page in turn, labelled.

Skipped, saying why, when chromium, chromedriver or selenium is missing (``.ci/run`` installs
Debian's ``chromium`` and ``chromium-driver``). ``python tests/test_dashboard_browser.py OUT.png``
takes the picture of the docs (``docs/figures/dashboard.png``) the same way.
"""

from __future__ import annotations

import json
import shutil
import socket
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import rt

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1400,1250",
)
DURATION = 60.0
"""Scenario seconds of the local run: 10 s of wall time at the tests' time scale."""


def tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def api_state(url: str) -> dict[str, Any] | None:
    """``/api/state`` of the dashboard at ``url``, or ``None`` while nothing serves there."""
    try:
        with urllib.request.urlopen(f"{url}api/state", timeout=5) as resp:
            out: dict[str, Any] = json.load(resp)
            return out
    except OSError:
        return None


def start_browser(webdriver: Any, profile: Path) -> Any:
    """Headless Chromium with a fresh profile, driven through Debian's chromedriver."""
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def dom_counters(driver: Any) -> dict[str, str]:
    """``{data-key: text}`` of every counter the page shows."""
    cells = driver.find_elements("css selector", "[data-key]")
    return {c.get_attribute("data-key"): c.text for c in cells}


def lookup(state: dict[str, Any], key: str) -> Any:
    """``state["counters"]["rejected"]["late"]`` for ``"counters.rejected.late"``."""
    value: Any = state
    for part in key.split("."):
        value = value[part]
    return value


def shown(value: Any) -> str:
    """How the page writes a value (``static/app.js``, ``drawCounters``)."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "-"
    if isinstance(value, float):  # JavaScript has one number type: String(7.0) is "7"
        return str(int(value)) if value.is_integer() else f"{value:.3f}"
    return str(value)


def follow_live_run(
    driver: Any, tmp: Path, shots: Path | None = None, rt_priority: int = 0
) -> dict[str, Any]:
    """Remote (thread) + relay + ``local --dashboard`` (processes), the page open all along;
    what the page showed, and ``/api/state`` at the end."""
    port = tcp_port()
    url = f"http://127.0.0.1:{port}/"
    seen: dict[str, Any] = {}
    with rt.remote_thread(None) as (_, _, raddr), rt.Processes() as procs:
        relay = procs.start(
            ["relay", "--listen", "127.0.0.1:0", "--to", f"{raddr[0]}:{raddr[1]}"]
            + ["--time-scale", str(rt.SCALE), "--duration", "300", "--seed", "3"]
        )
        # The local waits for its instant (--start-at -) until the page is up: a loaded
        # machine's browser, slow to start, would otherwise first see a finished run.
        local = procs.start(
            rt.local_args(tmp, rt.address(relay), DURATION)
            + ["--dashboard", f"127.0.0.1:{port}", "--dashboard-hold", "120"]
            + ["--rt-priority", str(rt_priority), "--start-at", "-"],
            stdin=True,
        )
        assert local.stdout is not None and local.stdin is not None
        assert local.stdout.readline().strip() == "dualrate local: ready"
        rt.wait_for(lambda: api_state(url) is not None)
        driver.get(url)
        status = lambda: driver.find_element("id", "status").text  # noqa: E731
        rt.wait_for(lambda: status() == "running", 120)  # the page has its first state
        local.stdin.write(f"{time.monotonic() + 0.5}\n")
        local.stdin.close()
        periods = lambda: int(driver.find_element("id", "periods").text or 0)  # noqa: E731
        rt.wait_for(lambda: periods() > 0, 120)
        first, p1 = driver.get_screenshot_as_png(), periods()
        # the next periods, however slowly a loaded machine draws them (or the run's end)
        rt.wait_for(lambda: periods() >= p1 + 4 or status() == "finished", 120)
        second, p2 = driver.get_screenshot_as_png(), periods()
        seen["shots_differ"], seen["periods"] = first != second, (p1, p2)
        rt.wait_for(lambda: status() == "finished", 120)
        rt.wait_for(lambda: api_state(url) is not None)
        time.sleep(0.5)  # the page's last drawing (one animation frame)
        seen["state"] = api_state(url)
        seen["dom"] = dom_counters(driver)
        seen["dom_periods"] = periods()
        seen["strategy"] = driver.find_element("id", "strategy").text
        if shots is not None:
            driver.save_screenshot(str(shots))
        seen["exit"] = rt.stop(local)  # SIGTERM ends the hold
        seen["stats"] = json.loads((tmp / "l.json").read_text())
    return seen


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("needs chromium and chromedriver (apt-get install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (pip, dev)")
    tmp = tmp_path_factory.mktemp("live")
    driver = start_browser(webdriver, tmp / "profile")
    try:
        yield follow_live_run(driver, tmp, shots=tmp / "dashboard.png")
    finally:
        driver.quit()


@rt.realtime
def test_page_plots_update_while_the_run_goes_on(live: dict[str, Any]) -> None:
    p1, p2 = live["periods"]
    # The page drew a part of the run, then more: it updates while the run goes on. (Its
    # status read after the first drawing could already say finished on a loaded machine:
    # the page showed 255 of 300 periods first, in one loaded run of make test.)
    assert 0 < p1 < live["state"]["run"]["periods_total"]
    assert p2 > p1
    assert live["shots_differ"]


@rt.realtime
def test_page_counters_equal_api_state(live: dict[str, Any]) -> None:
    state, dom = live["state"], live["dom"]
    assert state["status"] == "finished" and live["exit"] == 0
    assert live["dom_periods"] == state["periods"] == state["run"]["periods_total"]
    assert live["strategy"] == "DI-P"
    want = {
        "counters.received",
        "counters.accepted",
        *(f"counters.rejected.{r}" for r in state["counters"]["rejected"]),
        *(f"counters.applied.{s}" for s in state["counters"]["applied"]),
        *(f"faults.{f}" for f in state["faults"]),
        "lateness.p99_ms",
    }
    assert want <= set(dom)
    assert {k: dom[k] for k in dom} == {k: shown(lookup(state, k)) for k in dom}


@rt.realtime
def test_page_counters_are_the_runs_stats(live: dict[str, Any]) -> None:
    """The page's final counts are those of the local's ``--stats`` file."""
    state, stats = live["state"], live["stats"]
    c = state["counters"]
    assert (c["received"], c["accepted"], c["rejected"]) == (
        stats["received"],
        stats["accepted"],
        stats["rejected"],
    )
    assert state["faults"]["longest_missing_run"] == stats["longest_missing_run"]
    assert state["lateness"]["n"] == stats["lateness_ms"]["n"]


@rt.realtime
def test_experiment_serves_each_run_in_turn_labelled(tmp_path: Path) -> None:
    """``experiment --dashboard``: while it goes on, the address serves the run of the
    moment; every run (nominal, DD-NP, DI-P) is seen there with its strategy as label."""
    port = tcp_port()
    url = f"http://127.0.0.1:{port}/"
    args = ["experiment", "--strategy", "di-p", "--duration", "8", "--time-scale"]
    args += [str(rt.SCALE), "--out", str(tmp_path / "exp"), "--dashboard", str(port)]
    seen: set[tuple[str, str]] = set()
    with rt.Processes() as procs:
        p = procs.start(args)
        end = time.monotonic() + 300
        while p.poll() is None and time.monotonic() < end:
            st = api_state(url)
            if st is not None:
                seen.add((st["run"]["strategy"], st["run"]["label"]))
            time.sleep(0.05)
        assert p.wait(30) == 0
    assert seen == {(s, f"experiment: {s}") for s in ("nominal", "dd-np", "di-p")}


def _two_free_ports() -> int:
    """A port such that it and the next one were free a moment ago."""
    for _ in range(50):
        port = tcp_port()
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port
    raise AssertionError("no two consecutive free ports")


@rt.realtime
def test_a_two_axis_experiment_serves_each_axis_on_its_port_labelled(tmp_path: Path) -> None:
    """``experiment --scenario lissajous --dashboard PORT``: the X local serves on PORT and the
    Y local on PORT + 1; every run (nominal, DD-NP, DI-P) is seen on each with its strategy
    and axis as label, and the stderr names both addresses."""
    port = _two_free_ports()
    urls = {a: f"http://127.0.0.1:{port + i}/" for i, a in enumerate(("x", "y"))}
    args = ["experiment", "--scenario", "lissajous", "--strategy", "di-p", "--duration", "8"]
    args += ["--time-scale", str(rt.SCALE), "--out", str(tmp_path / "exp")]
    args += ["--dashboard", str(port)]
    seen: set[tuple[str, str, str]] = set()
    with rt.Processes() as procs:
        p = procs.start(args)
        end = time.monotonic() + 300
        while p.poll() is None and time.monotonic() < end:
            for a, url in urls.items():
                st = api_state(url)
                if st is not None:
                    seen.add((a, st["run"]["strategy"], st["run"]["label"]))
            time.sleep(0.05)
        assert p.wait(30) == 0
        assert p.stderr is not None
        err = p.stderr.read()
    want = {
        (a, s, f"experiment: {s}, axis {a}") for a in urls for s in ("nominal", "dd-np", "di-p")
    }
    assert seen == want
    assert (
        f"axis x on {urls['x']}, axis y on {urls['y']}, both on {urls['x']}axes?peer={urls['y']}"
        in err
    )


if __name__ == "__main__":  # the docs' picture: python tests/test_dashboard_browser.py OUT.png
    from selenium import webdriver as _webdriver

    with tempfile.TemporaryDirectory() as folder:
        _driver = start_browser(_webdriver, Path(folder) / "profile")
        try:
            # SCHED_FIFO where allowed, as `experiment` runs the local
            from dualrate.runtime.realtime import rt_priority_available

            prio = rt_priority_available()
            follow_live_run(_driver, Path(folder), shots=Path(sys.argv[1]), rt_priority=prio)
        finally:
            _driver.quit()
    print(f"wrote {sys.argv[1]}")
