"""The two-axis page (``/axes?peer=URL``) in headless Chromium: the dashboards of two axes,
each a :class:`~dualrate.runtime.dashboard.server.DashboardServer` on its own port holding a
made-up run, one page that reads both (the peer's ``/api/state`` from another origin).

The page must pair the periods both axes have closed by ``k`` and draw the path ``(x, y)``
of those periods against the reference's ``(r_x, r_y)``, tell the axes apart by plant id
(1: X, 2: Y) whichever server it came from, and show each axis's counters in its column.
Skipped, saying why, without chromium, chromedriver or selenium.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

import rt
from dualrate.runtime.dashboard.state import Update
from test_dashboard_browser import CHROMEDRIVER, CHROMIUM, start_browser

NT = 0.2


def made_up_run(plant_id: int, periods: int, phase: float) -> Any:
    """A dashboard server (not started) holding ``periods`` closed periods of one axis:
    ``r = 0.05 cos(0.5 t + phase)``, ``y = 0.9 r``."""
    from dualrate.runtime.dashboard.server import DashboardServer

    run = {"strategy": "di-p", "plant_id": plant_id, "session": str(100 + plant_id),
           "label": f"axis {plant_id}", "NT": NT, "periods_total": 200}  # fmt: skip
    srv = DashboardServer(run)
    rows = []
    for k in range(periods):
        t = k * NT
        r = 0.05 * math.cos(0.5 * t + phase)
        rows.append((k, t, r, 0.9 * r, "actual", 0.01, False, False))
    n = periods
    srv.state.apply(Update(records=tuple(rows), actions=(), lateness=(1e-5,) * n,
                           counters={"received": n + plant_id, "accepted": n,
                                     "applied": {"actual": n}},
                           finished=False, dropped=0))  # fmt: skip
    return srv


@pytest.fixture(scope="module")
def driver(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip("needs chromium and chromedriver (apt-get install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (pip, dev)")
    pytest.importorskip("aiohttp", reason="needs the dashboard extra")
    d = start_browser(webdriver, tmp_path_factory.mktemp("axes") / "profile")
    try:
        yield d
    finally:
        d.quit()


@pytest.mark.parametrize("page_on", ["x", "y"])
def test_the_two_axis_page_draws_the_path_of_the_periods_both_closed(
    driver: Any, page_on: str
) -> None:
    """X has closed 40 periods, Y 25: the page, served by either, pairs the 25 and draws
    them in the plane; each axis's plot has its own periods; the counters are per axis."""
    x, y = made_up_run(1, 40, 0.0), made_up_run(2, 25, math.pi / 2)
    try:
        hx, px = x.start("127.0.0.1", 0)
        hy, py = y.start("127.0.0.1", 0)
        own, peer = ((hx, px), (hy, py)) if page_on == "x" else ((hy, py), (hx, px))
        driver.get(f"http://{own[0]}:{own[1]}/axes?peer=http://{peer[0]}:{peer[1]}/")
        rt.wait_for(lambda: driver.find_element("id", "paired").text == "25")
        data = driver.execute_script(
            "const d = (id) => document.getElementById(id).data;"
            "return {xy: d('plot-xy'), x: d('plot-x'), y: d('plot-y')};"
        )
        ry_x = [0.05 * math.cos(0.5 * k * NT) for k in range(25)]
        ry_y = [0.05 * math.cos(0.5 * k * NT + math.pi / 2) for k in range(25)]
        ref, path = data["xy"]
        assert ref["x"] == pytest.approx(ry_x, abs=1e-15)
        assert ref["y"] == pytest.approx(ry_y, abs=1e-15)
        assert path["x"] == pytest.approx([0.9 * v for v in ry_x], abs=1e-15)
        assert path["y"] == pytest.approx([0.9 * v for v in ry_y], abs=1e-15)
        assert len(data["x"][1]["y"]) == 40 and len(data["y"][1]["y"]) == 25
        assert driver.find_element("id", "periods-x").text == "40"
        assert driver.find_element("id", "periods-y").text == "25"
        cells = driver.find_elements("css selector", "[data-key='counters.received']")
        assert {c.get_attribute("data-axis"): c.text for c in cells} == {"x": "41", "y": "27"}
    finally:
        x.stop()
        y.stop()
