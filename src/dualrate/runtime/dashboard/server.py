"""The dashboard's web server: aiohttp on a thread of its own, with its own asyncio loop.

:class:`DashboardServer` serves

- ``/``: the page (``static/index.html`` and ``static/app.js``, package data);
- ``/plotly.min.js``: plotly.js from the installed ``plotly`` package's files, so the page
  needs no internet;
- ``/axes?peer=URL``: the page of two axes (``static/axes.html``, ``static/axes.js``), this
  server's and the one at ``URL`` (the other axis's local): each axis against time and the
  path in the plane, Figure 12 as it runs;
- ``/api/state``: :meth:`~dualrate.runtime.dashboard.state.DashboardState.snapshot` as JSON
  (readable from any origin: the two-axis page of the other axis's server reads it).
  Query: ``since`` (first period, default 0), ``limit`` (periods at most, default all) and
  ``wait`` (seconds, at most 10: answer when a period after ``since`` has closed, or the run
  has ended, or that time has passed; the page long-polls so).

The control loop's :class:`~dualrate.runtime.dashboard.state.Feed` wakes the server's loop
after each update (``call_soon_threadsafe``: a byte on a socket, it never blocks); the loop
then drains the feed and answers the waiting requests. So the server does its work just after
the period's measurement went out, not near an actuation deadline; it also drains every
``poll`` seconds. A client that goes away or reads slowly only costs its own connection.

Examples
--------
>>> import json, urllib.request
>>> srv = DashboardServer({"NT": 0.2, "strategy": "di-p"})
>>> host, port = srv.start("127.0.0.1", 0)
>>> with urllib.request.urlopen(f"http://{host}:{port}/api/state") as resp:
...     state = json.load(resp)
>>> state["status"], state["periods"], state["run"]["strategy"]
('running', 0, 'di-p')
>>> srv.stop()
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from aiohttp import web

from dualrate.runtime.dashboard.state import DashboardState, Feed

STATIC = Path(__file__).with_name("static")
MAX_WAIT = 10.0
"""Longest long-poll of ``/api/state``, s."""
SWITCH_INTERVAL = 0.0002
"""The interpreter's thread switch interval while a dashboard serves, s (Python's default is
0.005): how long the loop's thread waits at most for the lock the server thread holds."""


def plotly_js() -> Path:
    """``plotly.min.js`` of the installed ``plotly`` package (found without importing it).

    Raises
    ------
    FileNotFoundError
        When plotly is not installed or has no ``package_data/plotly.min.js``.
    """
    spec = importlib.util.find_spec("plotly")
    places = list(spec.submodule_search_locations or []) if spec is not None else []
    for place in places:
        path = Path(place) / "package_data" / "plotly.min.js"
        if path.is_file():
            return path
    raise FileNotFoundError("plotly.min.js: the 'plotly' package is not installed")


def _query(request: web.Request, name: str, default: float, low: float, high: float) -> float:
    text = request.query.get(name)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise web.HTTPBadRequest(text=f"{name}: {text!r} is not a number") from None
    if not low <= value <= high:
        raise web.HTTPBadRequest(text=f"{name}: must be in {low:g}..{high:g}")
    return value


def _realtime_thread(priority: int) -> str:
    """``SCHED_FIFO`` at ``priority`` for the calling thread (Linux); what was obtained."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return f"normal ({getattr(exc, 'strerror', None) or exc})"
    return f"fifo:{priority}"


class DashboardServer:
    """The dashboard of one run: a :class:`Feed` for the loop, a server thread for the page.

    Parameters
    ----------
    run : mapping
        What the run is (:class:`DashboardState`'s ``run``).
    feed : Feed or None
        The feed the loop calls (a new one by default).
    poll : float
        Seconds between the server's own drains of the feed (besides the wake-ups).
    priority : int
        ``SCHED_FIFO`` priority of the server thread (0: normal scheduling). Give it one
        (below the loop's) when the loop has one: a server thread preempted by other
        processes while it holds the interpreter lock would hold the loop up with it.
    switch_interval : float or None
        :func:`sys.setswitchinterval` at :meth:`start` (process-wide, only ever lowered;
        ``None``: leave it).
    """

    def __init__(
        self,
        run: Mapping[str, Any],
        *,
        feed: Feed | None = None,
        poll: float = 0.25,
        priority: int = 0,
        switch_interval: float | None = SWITCH_INTERVAL,
    ):
        self.feed = feed if feed is not None else Feed()
        self.state = DashboardState(run)
        self.poll = poll
        self.priority = priority
        self.switch_interval = switch_interval
        self.scheduler = "normal"
        self.address: tuple[str, int] | None = None
        self._js = plotly_js()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._changed: asyncio.Event | None = None

    # -- the control thread's side ---------------------------------------------------------
    def start(self, host: str, port: int, timeout: float = 30.0) -> tuple[str, int]:
        """Bind ``host:port`` (0: any free port) and serve on a new thread; returns the
        address bound. Raises the ``OSError`` of the bind (a port in use)."""
        ready = threading.Event()
        errors: list[BaseException] = []
        if self.switch_interval is not None:
            sys.setswitchinterval(min(sys.getswitchinterval(), self.switch_interval))
        self._thread = threading.Thread(
            target=self._main,
            args=(host, port, ready, errors),
            name="dualrate-dashboard",
            daemon=True,
        )
        self._thread.start()
        if not ready.wait(timeout):
            raise TimeoutError(f"dashboard: the server did not start in {timeout:g} s")
        if errors:
            self._thread.join()
            raise errors[0]
        assert self.address is not None
        return self.address

    def stop(self, hold: float = 0.0, stop: Callable[[], bool] = lambda: False) -> None:
        """Keep serving ``hold`` more seconds (until ``stop()``), then end the thread."""
        end = time.monotonic() + hold
        while time.monotonic() < end and not stop():
            time.sleep(0.05)
        loop, stopping = self._loop, self._stopping
        if loop is not None and stopping is not None:
            try:
                loop.call_soon_threadsafe(stopping.set)
            except RuntimeError:  # the loop has already ended
                pass
        if self._thread is not None:
            self._thread.join(10.0)

    def _wake(self) -> None:
        loop = self._loop
        if loop is not None:
            try:
                loop.call_soon_threadsafe(self._drain)
            except RuntimeError:  # closed
                pass

    # -- the server thread -----------------------------------------------------------------
    def _main(
        self, host: str, port: int, ready: threading.Event, errors: list[BaseException]
    ) -> None:
        if self.priority > 0:
            self.scheduler = _realtime_thread(self.priority)
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self._stopping, self._changed = asyncio.Event(), asyncio.Event()
        runner = web.AppRunner(self._app(), access_log=None, shutdown_timeout=1.0)
        try:
            loop.run_until_complete(runner.setup())
            site = web.TCPSite(runner, host, port)
            loop.run_until_complete(site.start())
            bound = runner.addresses[0]
            self.address = (str(bound[0]), int(bound[1]))
        except BaseException as exc:
            errors.append(exc)
            loop.run_until_complete(runner.cleanup())
            loop.close()
            ready.set()
            return
        self._loop = loop
        self.feed.wake = self._wake
        ready.set()
        try:
            loop.run_until_complete(self._serve())
        finally:
            self.feed.wake = None
            self._changed.set()
            loop.run_until_complete(runner.cleanup())
            self._loop = None
            loop.close()

    async def _serve(self) -> None:
        assert self._stopping is not None
        while not self._stopping.is_set():
            self._drain()
            try:
                await asyncio.wait_for(self._stopping.wait(), self.poll)
            except TimeoutError:
                pass
        self._drain()

    def _drain(self) -> None:
        updates = self.feed.drain()
        for u in updates:
            self.state.apply(u)
        if updates and self._changed is not None:
            self._changed.set()
            self._changed = asyncio.Event()

    def _app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self._file(STATIC / "index.html", "text/html"))
        app.router.add_get("/app.js", self._file(STATIC / "app.js", "text/javascript"))
        app.router.add_get("/axes", self._file(STATIC / "axes.html", "text/html"))
        app.router.add_get("/axes.js", self._file(STATIC / "axes.js", "text/javascript"))
        app.router.add_get("/dashboard.css", self._file(STATIC / "dashboard.css", "text/css"))
        app.router.add_get("/plotly.min.js", self._file(self._js, "text/javascript", 3600))
        app.router.add_get("/api/state", self._api_state)
        app.router.add_get("/favicon.ico", self._no_content)
        return app

    @staticmethod
    async def _no_content(request: web.Request) -> web.Response:
        return web.Response(status=204)

    @staticmethod
    def _file(path: Path, content_type: str, max_age: int = 0) -> Callable[[web.Request], Any]:
        headers = {
            "Content-Type": content_type,
            "Cache-Control": f"max-age={max_age}" if max_age else "no-cache",
        }

        async def handler(request: web.Request) -> web.FileResponse:
            return web.FileResponse(path, headers=headers)

        return handler

    async def _api_state(self, request: web.Request) -> web.Response:
        since = int(_query(request, "since", 0, 0, 2**31))
        limit = _query(request, "limit", -1, 1, 2**31) if "limit" in request.query else None
        wait = _query(request, "wait", 0.0, 0.0, MAX_WAIT)
        self._drain()
        st = self.state
        changed = self._changed
        if wait > 0 and st.periods <= since and not st.finished and changed is not None:
            try:
                await asyncio.wait_for(changed.wait(), wait)
            except TimeoutError:
                pass
        body = st.snapshot(since, None if limit is None else int(limit))
        return web.Response(
            text=json.dumps(body, separators=(",", ":")),
            content_type="application/json",
            # read by the two-axis page of the other axis's server too (another port)
            headers={"Cache-Control": "no-store", "Access-Control-Allow-Origin": "*"},
        )
