"""The runtime's sessions over an in-memory link: no sockets, no wall clock, no sleeping.

A :class:`~dualrate.runtime.local_session.LocalSession` and a
:class:`~dualrate.runtime.remote_session.RemoteSession` exchange datagrams on a virtual clock
(``tests/inmemory.py``), with the relay's impairers in between where it matters.
"""

from __future__ import annotations

import dataclasses
import heapq
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualrate.network.delay import Constant
from dualrate.network.realisation import Realisation
from dualrate.runtime.impairment import Impairer, Impairment, link_impairments
from dualrate.runtime.plant_io import trajectory
from dualrate.runtime.remote_plants import default_wait_lr
from dualrate.scenarios import Scenario, load_scenario
from dualrate.simulate import simulate
from inmemory import Link, local_session, remote_session

STRATEGIES = ["nominal", "dd-np", "dd-p", "di-p"]


def delayed(seconds: float) -> Impairer:
    return Impairer(Impairment(delay=Constant(seconds)), "lr", seed=0)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_clean_link_every_period_actual(strategy: str) -> None:
    """20 ms each way, no loss: every measurement answered within its period."""
    sc = load_scenario("experiment")
    local, plant = local_session(sc, strategy, duration=4.0)
    remote = remote_session(sc, strategy)
    st = Link(local, remote, plant, lr=delayed(0.02), rl=delayed(0.02)).run().stats
    assert st["periods"] == 20
    assert st["packets"]["applied_rl"] == 20 and st["sources"] == {"actual": 20}
    assert st["rejected"] == {} and st["accepted"] == st["received"] == 20
    assert_allclose([st["tau_ms"][q] for q in ("p50", "max")], [40.0, 40.0], rtol=1e-9)
    assert remote.stats()["plants"]["1:100"]["recv_lr"] == 20
    assert max(abs(r.y) for r in local.records) > 0.01  # the loop is closed


def constant_delay_scenario(tmp_path: Path) -> Scenario:
    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text()
    old = 'law = "shifted-exponential"  # (2.2)\neta = 0.04\nphi = 0.01\nmax = 0.08'
    assert old in text
    (tmp_path / "constant.toml").write_text(text.replace(old, 'law = "constant"\nvalue = 0.04'))
    return load_scenario(str(tmp_path / "constant.toml"))


@pytest.mark.parametrize("strategy", ["dd-np", "dd-p", "di-p"])
def test_sessions_make_the_simulators_trajectory(tmp_path: Path, strategy: str) -> None:
    """The runtime's sessions through the relay's impairers (the scenario's seeded losses, a
    constant 40 ms round trip split in halves) against ``simulate`` replaying the run's own
    trace: the output agrees at every basic period to round-off (the runtime integrates the
    plant between the real actuation instants, the simulator steps it at t)."""
    sc = constant_delay_scenario(tmp_path)
    duration = 6.0
    local, plant = local_session(sc, strategy, duration=duration)
    remote = remote_session(sc, strategy, wait_lr=default_wait_lr(sc.config, 0.04))
    imps = link_impairments(sc)
    link = Link(
        local, remote, plant, lr=Impairer(imps["lr"], "lr", 4), rl=Impairer(imps["rl"], "rl", 4)
    )
    report = link.run()
    trace = report.realisation()
    lr_lost = np.array([d.lost for d in link.decisions["lr"]])
    assert lr_lost.any() and trace.rl_lost.any(), "the seed should lose packets both ways"
    real = Realisation(lr_lost, trace.rl_lost, trace.tau)
    sim = simulate(sc.system(), strategy, real, duration=duration)
    y, _ = trajectory(sc.plant(), report.events, sim.t)
    assert_allclose(y, sim.y, rtol=0, atol=1e-12)  # m; the step is 0.05 m


def test_remote_outage_predictions_then_fallback_then_recovery() -> None:
    """The remote is gone for 5 s (datagrams to it are dropped), then a new remote process
    (a new session) takes over: the local rides H periods on the estimates, then the
    fallback, and is back to actual in the first period of the new remote."""
    sc = load_scenario("experiment")
    H, NT = sc.config.horizon, sc.config.timing.NT
    lines: list[str] = []
    local, plant = local_session(sc, duration=20.0, log=lines.append)
    link = Link(local, remote_session(sc, session_id=200), plant)
    link.run(until=4.0 - 0.01)  # periods 0..19 answered
    link.remote = None
    link.run(until=9.0 - 0.01)  # periods 20..44: no remote
    link.remote = remote_session(sc, session_id=300)
    report = link.run()
    src = [r.source for r in report.records]
    assert src == ["actual"] * 20 + ["predicted"] * H + ["fallback"] * (25 - H) + ["actual"] * 55
    assert [r.rl_lost for r in report.records].count(True) == 25 == link.dropped
    st = report.stats
    assert st["fallback_changes"] == [
        {"k": 20 + H, "change": "enter"},
        {"k": 45, "change": "leave"},
    ]
    assert st["sessions"] == 2 and st["rejected"] == {} and st["longest_missing_run"] == 25
    assert lines[0].startswith(f"dualrate local: k={20 + H} t={(20 + H) * NT:.3f}: fallback")
    assert lines[1].startswith("dualrate local: k=45 t=9.000: leaves fallback 'hold'")


def test_a_late_measurement_gets_the_estimated_packet_and_is_refused_late() -> None:
    """lr delays of 20 ms, but one measurement held 150 ms: the remote's waiting time (80 ms)
    expires first and the estimated packet goes; the measurement is then ``late``."""
    sc = load_scenario("experiment")
    local, plant = local_session(sc, duration=2.0)
    remote = remote_session(sc)

    class OneLate(Impairer):
        def process(self, data: bytes, now: float):  # type: ignore[no-untyped-def]
            out = super().process(data, now)
            if self.seq == 6:  # the measurement of period 5
                out = [dataclasses.replace(d, send_time=now + 0.15) for d in out]
            return out

    lr = OneLate(Impairment(delay=Constant(0.02)), "lr", seed=0)
    report = Link(local, remote, plant, lr=lr, rl=delayed(0.02)).run()
    rec = report.records[5]
    assert (rec.source, rec.lr_lost, rec.rl_lost) == ("actual", True, False)
    assert_allclose(rec.tau, 0.02 + 0.08 + 0.02, rtol=1e-9)  # base + wait, then rl
    rs = remote.stats()
    assert rs["rejected"] == {"late": 1} and rs["packets"]["stale_lr"] == 1
    assert rs["applied"] == {"actual": 9, "predicted": 1, "fallback": 0}
    assert report.stats["sources"] == {"actual": 10}


def test_a_clean_nominal_run_logs_no_fallback_and_counts_none() -> None:
    """Nominal's packets carry no estimates: over a network, ``[0, tau)`` of every period
    holds the previous action (``held``) until the period's packet comes. Nothing is
    missing, so nothing enters the fallback (the relay's ``--no-impairment`` run)."""
    sc = load_scenario("experiment")
    lines: list[str] = []
    local, plant = local_session(sc, "nominal", duration=4.0, log=lines.append)
    remote = remote_session(sc, "nominal")
    st = Link(local, remote, plant, lr=delayed(0.001), rl=delayed(0.001)).run().stats
    assert lines == [] and st["fallback_changes"] == []
    # per period: held at the start, then the packet and N - 1 = 1 tick, both actual
    assert st["applied"] == {"actual": 40, "predicted": 0, "fallback": 0, "held": 20}
    assert st["sources"] == {"actual": 20}


def test_a_nominal_run_whose_packet_is_missing_falls_back_in_the_next_period() -> None:
    """A nominal period is held until its packet comes; one that ended without it is a
    missing packet, and the next period starts in the fallback, logged as such (nominal
    carries no estimates to ride on)."""
    sc = load_scenario("experiment")
    lines: list[str] = []
    local, plant = local_session(sc, "nominal", duration=2.0, log=lines.append)
    link = Link(local, remote_session(sc, "nominal"), plant)
    link.run(until=1.0 - 0.01)  # periods 0..4 answered
    link.remote = None
    report = link.run()
    src = [r.source for r in report.records]
    assert src == ["actual"] * 5 + ["held"] + ["fallback"] * 4
    assert report.stats["fallback_changes"] == [{"k": 6, "change": "enter"}]
    assert lines == [
        "dualrate local: k=6 t=1.200: fallback 'hold' (no control packet or estimate: "
        "strategy nominal carries no estimates)"
    ]


def test_a_tick_handled_after_a_later_packet_applies_at_the_packets_instant() -> None:
    """A loaded local can take a datagram dated past the next fast tick before that tick (it
    read the socket, then was preempted past the deadline). The tick's action then reaches
    the plant after the packet's: the period's applied pieces say so (the tick's at the
    packet's instant, the last action there), and never go back in time. Before, the tick's
    piece was dated at its own instant, before the packet's, and the next period's start
    raised ``log: instants must not decrease``: the local ended with exit 2 (seen in a
    loaded two-axis experiment)."""
    sc = load_scenario("experiment")  # T = 0.1 s, N = 2, t = 1 ms: ticks at n = 0 and 100
    local, plant = local_session(sc, duration=1.0)
    link = Link(local, remote_session(sc), plant, lr=delayed(0.02), rl=delayed(0.02))
    link.run(until=0.23)  # period 1 began at 0.2; its control packet is due at 0.24
    packet = heapq.heappop(link._heap)
    assert packet.to == "local" and packet.at == pytest.approx(0.24)
    assert local.receive_datagram(packet.data, 0.35) is not None  # past the tick at 0.3
    link.run(until=0.41)  # the tick at 0.3, then period 2 begins
    pieces = local._prev_pieces  # period 1's, which period 2's measurement carries
    assert [n for n, _ in pieces] == sorted(n for n, _ in pieces)
    assert pieces[-1][0] == 150  # the tick's action, the last at the packet's instant
    report = link.run()
    assert len(report.records) == local.periods
    assert report.records[1].source == "actual"
