"""The two axes of Figure 12 without sockets: the axis scenarios, ``[axes]``, one remote
serving both plant ids, the per-axis sessions against the simulator, and ``simulate --axis``.
The real-time runs are in ``test_runtime_axes.py``."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.cli import main
from dualrate.errors import InputError
from dualrate.network.realisation import Realisation
from dualrate.runtime import protocol as P
from dualrate.runtime.children import Children, _read_line
from dualrate.runtime.experiment_axes import path_error, relay_seeds, start_together
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.impairment import Impairer, link_impairments
from dualrate.runtime.plant_io import trajectory
from dualrate.runtime.remote_plants import default_wait_lr
from dualrate.runtime.remote_session import RemoteSession
from dualrate.scenarios import load_scenario
from dualrate.scenarios.axes import AXIS_PLANT_IDS, axis_scenario, parse_axes
from dualrate.simulate import simulate
from dualrate.strategies import get
from inmemory import KEY, Link, local_session


def lissajous_text() -> str:
    return (resources.files("dualrate.scenarios") / "lissajous.toml").read_text()


def test_the_y_axis_has_reference_y_and_the_x_model() -> None:
    sc = load_scenario("lissajous")
    y = axis_scenario(sc, "y")
    assert y.reference == sc.reference_y and y.reference != sc.reference
    assert y.model is sc.model and axis_scenario(sc, "x") is sc


def test_a_scenario_without_reference_y_has_no_y_axis() -> None:
    with pytest.raises(InputError, match="reference_y"):
        axis_scenario(load_scenario("paper"), "y")
    with pytest.raises(InputError, match="--axes: axes: 'y'"):
        parse_axes("x,y", load_scenario("paper"))


@pytest.mark.parametrize(
    ("table", "network"), [("", "independent"), ('[axes]\nnetwork = "shared"\n', "shared")]
)
def test_axes_network_is_read(tmp_path: Path, table: str, network: str) -> None:
    base = lissajous_text()
    path = tmp_path / "s.toml"
    head, tail = base[: base.index("\n[axes]")], base[base.index("\n[choices]\n") :]
    path.write_text(head + "\n" + table + tail)
    assert load_scenario(str(path)).axes_network == network


def test_axes_needs_a_second_axis(tmp_path: Path) -> None:
    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text + '\n[axes]\nnetwork = "shared"\n')
    with pytest.raises(InputError, match="axes.network: needs a \\[reference_y\\]"):
        load_scenario(str(path))


def test_relay_seeds_shared_and_independent() -> None:
    assert relay_seeds(("x", "y"), 5, "shared") == {"x": 5, "y": 5}
    assert relay_seeds(("x", "y"), 5, "independent") == {"x": 5, "y": 6}


def test_path_error_is_the_euclidean_distance_summed() -> None:
    x, y = np.array([0.3, 0.0, -0.6]), np.array([0.4, 0.0, 0.8])
    assert_allclose(path_error(x, y, np.zeros(3), np.zeros(3)), 1.5, rtol=1e-12)


def measurement(plant_id: int, k: int, y: float) -> bytes:
    fingerprint = Fingerprint.of(load_scenario("lissajous").system(), get("di-p")).digest
    m = P.Datagram.measurement(
        plant_id=plant_id, session=5, seq=k, k=k, sent_at=0.0, y=y, x=(y, 0.0), u_last=0.0,
        fingerprint=fingerprint,
    )  # fmt: skip
    return P.encode(m, None)


def test_one_remote_answers_each_axis_with_its_own_reference() -> None:
    """The same measurement at t = 1 s from plant 1 and plant 2: the PI sees r_x(1) - y and
    r_y(1) - y, so the answers differ, each as the remote of that axis alone gives it."""
    sc = load_scenario("lissajous")
    systems = {AXIS_PLANT_IDS[a]: axis_scenario(sc, a).system() for a in ("x", "y")}

    def answer(remote: RemoteSession, plant_id: int) -> tuple[float, ...]:
        remote.receive_datagram(measurement(plant_id, 5, 0.01), ("l", plant_id), now=1.0)
        ((data, _),) = remote.datagrams_to_send(1.0)
        return P.decode(data, None).u_pi

    both = RemoteSession(sc.system(), get("di-p"), None, wait_lr=0.08, session_id=1,
                         systems=systems)  # fmt: skip
    ux, uy = answer(both, 1), answer(both, 2)
    alone_y = RemoteSession(axis_scenario(sc, "y").system(), get("di-p"), None, wait_lr=0.08,
                            session_id=1)  # fmt: skip
    assert ux != uy
    assert_allclose(uy, answer(alone_y, 2), rtol=0, atol=0)


def test_a_remote_refuses_an_axis_with_other_timing() -> None:
    sc = load_scenario("lissajous")
    other = dataclasses.replace(sc.config, Kp=1.0)
    with pytest.raises(ValueError, match="systems: plant 2"):
        RemoteSession(sc.system(), get("di-p"), None, wait_lr=0.08, session_id=1,
                      systems={2: sc.system(config=other)})  # fmt: skip


def constant_delay(sc_text: str, tmp_path: Path) -> Path:
    old = 'law = "shifted-exponential"  # (2.2)\neta = 0.04\nphi = 0.01\nmax = 0.08'
    assert old in sc_text
    path = tmp_path / "constant.toml"
    path.write_text(sc_text.replace(old, 'law = "constant"\nvalue = 0.04'))
    return path


@pytest.mark.parametrize("axis", ["x", "y"])
@pytest.mark.parametrize("strategy", ["dd-p", "di-p"])
def test_each_axis_sessions_make_the_simulators_trajectory(
    tmp_path: Path, axis: str, strategy: str
) -> None:
    """Each axis's local and the remote serving both axes, through the relay's impairers
    (seeded losses, a constant 40 ms round trip), against ``simulate`` of that axis replaying
    the run's trace: equal to round-off."""
    sc = load_scenario(str(constant_delay(lissajous_text(), tmp_path)))
    ax = axis_scenario(sc, axis)
    duration = 6.0
    local, plant = local_session(ax, strategy, duration=duration, plant_id=AXIS_PLANT_IDS[axis])
    systems = {AXIS_PLANT_IDS[a]: axis_scenario(sc, a).system() for a in ("x", "y")}
    remote = RemoteSession(sc.system(), get(strategy), KEY, session_id=200,
                           wait_lr=default_wait_lr(sc.config, 0.04), systems=systems)  # fmt: skip
    imps = link_impairments(sc)
    link = Link(
        local, remote, plant, lr=Impairer(imps["lr"], "lr", 4), rl=Impairer(imps["rl"], "rl", 4)
    )
    report = link.run()
    trace = report.realisation()
    lr_lost = np.array([d.lost for d in link.decisions["lr"]])
    assert lr_lost.any() and trace.rl_lost.any(), "the seed should lose packets both ways"
    sim = simulate(ax.system(), strategy, Realisation(lr_lost, trace.rl_lost, trace.tau),
                   duration=duration)  # fmt: skip
    y, _ = trajectory(ax.plant(), report.events, sim.t)
    assert_allclose(y, sim.y, rtol=0, atol=1e-12)  # m; the amplitude is 0.05 m


def test_simulate_axis_y_tracks_reference_y(tmp_path: Path) -> None:
    code = main(["simulate", "--scenario", "lissajous", "--axis", "y", "--strategy", "di-p",
                 "--duration", "2", "--out", str(tmp_path)])  # fmt: skip
    assert code == 0
    data = np.loadtxt(tmp_path / "di-p.csv", delimiter=",", skiprows=1)
    ref_y = load_scenario("lissajous").reference_y
    assert ref_y is not None
    want = [ref_y(float(t)) for t in data[:, 0]]
    assert_allclose(data[:, 1], want, rtol=0, atol=1e-10)  # m; the CSV has 9 digits
    assert json.loads((tmp_path / "summary.json").read_text())["di-p"]["IAE"] > 0


def test_local_start_at_in_the_past_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The error comes once the plant and the socket are open: both are closed, no file is
    written, and SIGINT and SIGTERM get back the handlers they had (run in-process)."""
    files = ["--log", str(tmp_path / "l.csv"), "--stats", str(tmp_path / "l.json")]
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    sockets = _open_sockets()
    code = main(["local", "--scenario", "lissajous", "--axis", "y", "--remote", "127.0.0.1:9",
                 "--insecure", "--duration", "1", "--start-at", "1.0", *files])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("dualrate local: error: --start-at: start_at: the instant passed")
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert _open_sockets() == sockets
    assert list(tmp_path.iterdir()) == []


def _open_sockets() -> int:
    n = 0
    for fd in Path("/proc/self/fd").iterdir():
        with contextlib.suppress(OSError):  # a descriptor closed meanwhile
            n += str(fd.readlink()).startswith("socket:")
    return n


@pytest.mark.parametrize(
    ("given", "why"),
    [
        ("soon\n", "--start-at: stdin: not a number"),
        ("1.0\n", "--start-at: start_at: the instant passed"),
    ],
)
def test_local_start_at_stdin_says_ready_then_takes_the_instant_or_one_line_and_exit_2(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    given: str,
    why: str,
) -> None:
    """``--start-at -``: ``ready`` on stdout once set up, then the instant is read from stdin;
    a line that is not a finite number, or an instant that has passed, is one error line."""
    monkeypatch.setattr("sys.stdin", io.StringIO(given))
    files = ["--log", str(tmp_path / "l.csv"), "--stats", str(tmp_path / "l.json")]
    code = main(["local", "--scenario", "lissajous", "--axis", "y", "--remote", "127.0.0.1:9",
                 "--insecure", "--duration", "1", "--start-at", "-", *files])  # fmt: skip
    assert code == 2
    out, err = capsys.readouterr()
    assert out == "dualrate local: ready\n"
    assert err.strip().splitlines()[-1].startswith(f"dualrate local: error: {why}")


def test_the_locals_of_two_axes_get_their_instant_once_both_are_ready(tmp_path: Path) -> None:
    """``start_together``: a local that takes 2 s to set up (twice the lead) gets, as the one
    that was ready at once, an instant ``lead`` s after it said ready; an instant fixed at the
    launch would have passed."""
    echo = "import sys, time; time.sleep({}); print('dualrate local: ready', flush=True); "
    echo += "print(sys.stdin.readline().strip())"
    procs = {
        a: subprocess.Popen(
            [sys.executable, "-c", echo.format(delay)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for a, delay in (("x", 0.0), ("y", 2.0))
    }
    launched = time.monotonic()
    start_at = start_together(procs, {a: tmp_path / f"{a}.err" for a in procs}, 1.0)
    assert start_at >= launched + 2.0 + 1.0
    for p in procs.values():
        assert p.stdout is not None and p.wait(30) == 0
        assert float(p.stdout.read().strip()) == pytest.approx(start_at, abs=1e-6)
        p.stdout.close()


def _waiting_local(tmp_path: Path) -> tuple[Children, subprocess.Popen[str]]:
    """A local of ``--start-at -`` that has said it is ready and waits for its instant."""
    children = Children()
    files = ["--log", str(tmp_path / "l.csv"), "--stats", str(tmp_path / "l.json")]
    args = ["local", "--scenario", "lissajous", "--axis", "x", "--remote", "127.0.0.1:9",
            "--insecure", "--duration", "1", "--start-at", "-", *files]  # fmt: skip
    p = children.start("local x", args, tmp_path / "local.err", stdin=True)
    try:
        _read_line("local x", p, tmp_path / "local.err", "dualrate local: ready", 120.0)
    except BaseException:
        children.stop_all()
        raise
    return children, p


def test_a_local_waiting_for_its_instant_ends_when_the_experiment_stops(tmp_path: Path) -> None:
    """``Children.stop_all`` closes the stdin of a local still waiting for its instant
    (``--start-at -``): it reads the end, says so in one line and exits 2, before the
    SIGTERM that follows the grace (and the SIGKILL 5 s after that)."""
    children, p = _waiting_local(tmp_path)
    children.stop_all()
    # What holds under any load: it was not SIGKILLed. Given the grace to exit on its own it
    # exits 2 with one line; a SIGTERM sent after the grace may find it exiting, or still
    # waiting (it then ends as an interrupted local does, 0).
    assert p.returncode in (0, 2, -signal.SIGTERM)
    if p.returncode == 2:
        err = (tmp_path / "local.err").read_text().strip().splitlines()
        assert err[-1].startswith("dualrate local: error: --start-at: stdin: not a number")


def test_a_local_waiting_for_its_instant_ends_on_sigterm(tmp_path: Path) -> None:
    """SIGTERM while ``--start-at -`` waits for its line (stdin left open) ends the local
    as an interrupted run: exit 0, its stats complete with the reason, no period run. A
    blocking ``readline`` is resumed after the handler and would wait for ever."""
    children, p = _waiting_local(tmp_path)
    try:
        p.send_signal(signal.SIGTERM)
        code = p.wait(60)  # stdin still open: only the signal can end it
    finally:
        children.stop_all()
    assert code == 0, (tmp_path / "local.err").read_text()
    stats = json.loads((tmp_path / "l.json").read_text())
    assert (stats["complete"], stats["reason"]) == (False, "interrupted (SIGTERM)")
