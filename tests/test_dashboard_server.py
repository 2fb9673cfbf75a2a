"""The dashboard's server on a real socket on 127.0.0.1: ``/api/state``, the page, plotly.js,
the long poll woken by the feed, clients that misbehave, a port in use.

A server thread of this process serves a :class:`DashboardState` fed through its
:class:`Feed`, as the local's loop feeds it; the assertions are on what is served, never on
how fast.
"""

from __future__ import annotations

import argparse
import json
import socket
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest

import rt
from dualrate.errors import InputError
from dualrate.runtime.dashboard.options import experiment_dashboard, start_dashboard
from dualrate.runtime.dashboard.server import DashboardServer, plotly_js
from dualrate.runtime.dashboard.state import Update

pytestmark = rt.realtime


def update(k: int, *, finished: bool = False) -> Update:
    """Period ``k`` closed, two actuations in it, one lateness sample."""
    rec = (k, 0.2 * k, 0.05, 0.01 * k, "actual", 0.03, False, False)
    acts = ((0.2 * k, 0.1 * k), (0.2 * k + 0.03, 0.1 * k + 0.05))
    return Update((rec,), acts, (1e-4,), {"received": k + 1, "rejected": {}}, finished, 0)


@pytest.fixture
def server() -> Iterator[tuple[DashboardServer, str]]:
    srv = DashboardServer({"NT": 0.2, "strategy": "di-p", "session": "7"})
    host, port = srv.start("127.0.0.1", 0)
    try:
        yield srv, f"http://{host}:{port}"
    finally:
        srv.stop()


def get(url: str, timeout: float = 30.0) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=timeout) as resp:
            return resp.status, resp.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def state(url: str) -> dict[str, Any]:
    code, body = get(url)
    assert code == 200, body
    out: dict[str, Any] = json.loads(body)
    return out


def test_api_state_is_the_snapshot_of_what_was_fed(server: tuple[DashboardServer, str]) -> None:
    srv, base = server
    for k in range(5):
        srv.feed.updates.append(update(k))
    got = state(f"{base}/api/state")
    assert got == json.loads(json.dumps(srv.state.snapshot()))
    assert got["records"]["k"] == [0, 1, 2, 3, 4] and got["counters"]["received"] == 5
    assert len(got["actions"]["t"]) == 10


def test_api_state_pages_from_since(server: tuple[DashboardServer, str]) -> None:
    srv, base = server
    for k in range(6):
        srv.feed.updates.append(update(k))
    page = state(f"{base}/api/state?since=2&limit=3")
    assert (page["since"], page["next"], page["records"]["k"]) == (2, 5, [2, 3, 4])
    assert page["periods"] == 6


@pytest.mark.parametrize(
    ("query", "field"), [("since=x", "since"), ("limit=0", "limit"), ("wait=99", "wait")]
)
def test_bad_query_is_a_400_naming_the_field(
    server: tuple[DashboardServer, str], query: str, field: str
) -> None:
    _, base = server
    code, body = get(f"{base}/api/state?{query}")
    assert code == 400 and body.decode().startswith(f"{field}:")


def test_long_poll_answers_when_the_feed_wakes_the_server() -> None:
    """A request waiting for period 1 gets it once the feed's wake-up comes. The server's
    own drain is an hour apart, so only the request's drain (period 0) and the wake-up
    (period 1) bring anything in; a missed wake-up answers after 10 s without period 1."""
    srv = DashboardServer({"NT": 0.2}, poll=3600.0)
    host, port = srv.start("127.0.0.1", 0)
    try:
        srv.feed.updates.append(update(0))
        answers: list[dict[str, Any]] = []
        url = f"http://{host}:{port}/api/state?since=1&wait=10"
        waiter = threading.Thread(target=lambda: answers.append(state(url)))
        waiter.start()
        rt.wait_for(lambda: srv.state.periods == 1)  # the request is in, waiting
        srv.feed.updates.append(update(1))
        assert srv.feed.wake is not None
        srv.feed.wake()
        waiter.join(30)
    finally:
        srv.stop()
    assert answers and answers[0]["records"]["k"] == [1]


def test_page_and_plotly_are_served_from_the_package(server: tuple[DashboardServer, str]) -> None:
    _, base = server
    code, page = get(f"{base}/")
    assert code == 200 and b'src="plotly.min.js"' in page and b'src="app.js"' in page
    code, js = get(f"{base}/plotly.min.js")
    assert code == 200 and len(js) == plotly_js().stat().st_size
    code, app = get(f"{base}/app.js")
    assert code == 200 and b"/state" in app
    code, page = get(f"{base}/axes")
    assert code == 200 and b'src="plotly.min.js"' in page and b'src="axes.js"' in page
    code, app = get(f"{base}/axes.js")
    assert code == 200 and b"peer" in app
    code, css = get(f"{base}/dashboard.css")  # what the two pages share
    assert code == 200 and b"header" in css
    for path in ("/", "/axes"):
        assert b'href="dashboard.css"' in get(f"{base}{path}")[1]


def test_api_state_may_be_read_from_another_origin(server: tuple[DashboardServer, str]) -> None:
    """The two-axis page of one axis's server reads the other's ``/api/state``."""
    _, base = server
    with urllib.request.urlopen(f"{base}/api/state", timeout=30) as resp:
        assert resp.headers["Access-Control-Allow-Origin"] == "*"


def test_clients_that_stall_or_vanish_change_nothing(server: tuple[DashboardServer, str]) -> None:
    """One client asks for plotly.js and never reads, another sends half a request and
    goes; the feed still takes every update and another client is served all of them."""
    srv, base = server
    host, port = srv.address or ("", 0)
    stalled = socket.create_connection((host, port))
    stalled.sendall(b"GET /plotly.min.js HTTP/1.1\r\nHost: x\r\n\r\n")
    with socket.create_connection((host, port)) as gone:
        gone.sendall(b"GET /api/sta")
    for k in range(50):
        srv.feed.updates.append(update(k))
    got = state(f"{base}/api/state")
    stalled.close()
    assert got["records"]["k"] == list(range(50)) and srv.feed.dropped == 0


def test_port_in_use_is_one_line_naming_the_option() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(InputError, match=f"--dashboard: port: 127.0.0.1:{port} is already"):
            experiment_dashboard(str(port))
        args = argparse.Namespace(
            dashboard=str(port),
            dashboard_hold=0.0,
            dashboard_label=None,
            time_scale=1.0,
            rt_priority=0,
        )
        from dualrate.scenarios import load_scenario
        from inmemory import local_session

        session, _ = local_session(load_scenario("experiment"))
        with pytest.raises(InputError, match="--dashboard: port: .* already in use"):
            start_dashboard(args, session, scenario="experiment")


def test_two_axes_check_the_port_of_each_axis(capsys: pytest.CaptureFixture[str]) -> None:
    """With two axes, ``PORT + 1`` (the Y local's) is checked too: in use, it is one line
    naming it; free, stderr names both addresses."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1] - 1
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                pytest.skip(f"port {port} serves something")
        with pytest.raises(InputError, match=f"--dashboard: port: 127.0.0.1:{port + 1} is already"):
            experiment_dashboard(str(port), ("x", "y"))
    with pytest.raises(InputError, match="--dashboard: port: 65535: the axes take 2 ports"):
        experiment_dashboard("65535", ("x", "y"))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    try:
        assert experiment_dashboard(str(free), ("x", "y")) == f"127.0.0.1:{free}"
    except InputError:
        pytest.skip(f"port {free + 1} was taken meanwhile")
    err = capsys.readouterr().err
    assert f"axis x on http://127.0.0.1:{free}/, axis y on http://127.0.0.1:{free + 1}/" in err
    assert f"both on http://127.0.0.1:{free}/axes?peer=http://127.0.0.1:{free + 1}/" in err


def test_finished_run_answers_the_long_poll_at_once(server: tuple[DashboardServer, str]) -> None:
    srv, base = server
    srv.feed.updates.append(update(0, finished=True))
    got = state(f"{base}/api/state?since=1&wait=10")
    assert got["status"] == "finished" and got["records"]["k"] == []
