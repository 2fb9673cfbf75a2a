"""The black channel's eight error kinds, one injection each, without sockets or the wall clock.

Each test injects one kind of communication error (IEC 61784-3) and shows it refused under
its reason and counted, before anything reaches a controller. The local side's own checks
(``late``/``early``, fail-safe), restarts and a hostile link drive the sessions by hand or
over the in-memory link (``tests/inmemory.py``).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.period import Event
from dualrate.runtime import protocol as P
from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.impairment import Impairer, link_impairments
from dualrate.runtime.local_session import LocalSession
from dualrate.runtime.records import LoopFigures, local_stats
from dualrate.runtime.tags import TAG_SIZE
from dualrate.scenarios import load_scenario
from inmemory import KEY, Link, local_session, remote_session
from rt import CORRUPTION, expected_refusals, refusals


def ctrl(seq: int, k: int | None = None, *, session: int = 100, plant: int = 1) -> P.Datagram:
    return P.Datagram.control(
        plant_id=plant,
        session=session,
        seq=seq,
        k=seq if k is None else k,
        sent_at=0.0,
        u_pi=(0.1, 0.2, 0.3, 0.4),
        measured=True,
    )


def channel() -> BlackChannel:
    return BlackChannel(KEY, P.CONTROL, plant_id=1)


def refused(g: BlackChannel, data: bytes) -> str:
    with pytest.raises(Rejected) as exc:
        g.accept(data)
    return exc.value.reason


# -- the table, row by row ---------------------------------------------------------------


def test_corruption_is_refused_by_the_tag() -> None:
    g = channel()
    raw = bytearray(P.encode(ctrl(0), KEY))
    raw[P.HEADER_SIZE + 3] ^= 0x10  # a bit of u_PI,k
    assert refused(g, bytes(raw)) == "tag"
    assert g.stats.rejected == {"tag": 1} and g.stats.accepted == 0


def test_masquerade_without_the_key_is_refused() -> None:
    """A sender with another key (or a forged tag) cannot pass as the remote."""
    g = channel()
    assert refused(g, P.encode(ctrl(0), os.urandom(32))) == "tag"
    forged = P.encode(ctrl(1), KEY)[:-TAG_SIZE] + os.urandom(TAG_SIZE)
    assert refused(g, forged) == "tag"
    assert g.stats.rejected == {"tag": 2}


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"", "size"),
        (os.urandom(80), "magic"),
        (P.encode(ctrl(0), None), "insecure"),  # an unauthenticated packet inserted
        (P.encode(ctrl(0), KEY)[:40] + P.encode(ctrl(1), KEY)[40:], "tag"),  # spliced
    ],
    ids=["empty", "random", "unauthenticated", "spliced"],  # random bytes: the same ids in
)  # every pytest-xdist worker
def test_insertion_is_refused(data: bytes, reason: str) -> None:
    g = channel()
    assert refused(g, data) == reason
    assert g.stats.received == 1 and g.stats.accepted == 0


def test_addressing_is_refused_by_plant_id_and_direction() -> None:
    g = channel()
    assert refused(g, P.encode(ctrl(0, plant=2), KEY)) == "plant"
    meas = P.Datagram.measurement(
        plant_id=1, session=100, seq=0, k=0, sent_at=0.0, y=0.0, x=(0.0,), u_last=0.0
    )
    assert refused(g, P.encode(meas, KEY)) == "direction"  # a measurement sent back
    assert g.stats.rejected == {"plant": 1, "direction": 1}


def test_repetition_is_refused_as_replay() -> None:
    g = channel()
    raw = P.encode(ctrl(0), KEY)
    g.accept(raw)
    assert [refused(g, raw) for _ in range(3)] == ["replay"] * 3
    assert g.stats.accepted == 1 and g.stats.rejected == {"replay": 3}


def test_incorrect_sequence_left_of_the_window_is_refused_and_inside_it_accepted() -> None:
    """RFC 4303: an unseen number inside the 64-wide window is accepted (the local's own
    ``late`` check then decides whether a control packet may still be used)."""
    g = channel()
    g.accept(P.encode(ctrl(100), KEY))
    assert refused(g, P.encode(ctrl(36), KEY)) == "old"  # window is 37..100
    assert g.accept(P.encode(ctrl(37), KEY)).seq == 37
    assert g.accept(P.encode(ctrl(99), KEY)).seq == 99
    assert refused(g, P.encode(ctrl(99), KEY)) == "replay"
    assert g.stats.rejected == {"old": 1, "replay": 1}


def test_loss_is_counted_as_sequence_gaps() -> None:
    g = channel()
    for s in (0, 1, 5, 6, 10):  # 2, 3, 4 and 7, 8, 9 lost
        g.accept(P.encode(ctrl(s), KEY))
    assert g.stats.gaps == 6
    g.accept(P.encode(ctrl(8), KEY))  # one of them arrives after all
    assert g.stats.gaps == 5


def test_old_session_is_refused_after_a_restart() -> None:
    g = channel()
    g.accept(P.encode(ctrl(50, session=100), KEY))
    g.accept(P.encode(ctrl(0, session=200), KEY))  # restart: a newer session, seq from 0
    assert g.session_of(1) == 200 and g.stats.sessions == 2
    assert refused(g, P.encode(ctrl(51, session=100), KEY)) == "old-session"
    assert g.accept(P.encode(ctrl(1, session=200), KEY)).seq == 1


# -- the local side's own checks: unacceptable delay, fail-safe ----------------------------


def local(strategy: str = "di-p", fallback: str = "hold") -> tuple[LocalSession, list[str]]:
    lines: list[str] = []
    sc = load_scenario("experiment")
    s, _ = local_session(sc, strategy, duration=10.0, fallback=fallback, log=lines.append)
    return s, lines


def advance(s: LocalSession, until: float) -> None:
    """Handle the session's timers up to ``until`` (its measurements go nowhere)."""
    while (t := s.get_timer()) is not None and t <= until:
        step = s.handle_timer(t)
        if step is not None and step.event == Event.BEGIN:
            s.measure(0.0, (0.0, 0.0))
    s.datagrams_to_send(until)


@pytest.mark.parametrize("strategy", ["di-p", "dd-p"])
def test_unacceptable_delay_a_control_packet_older_than_its_period_is_not_applied(
    strategy: str,
) -> None:
    s, _ = local(strategy)
    NT = s.config.timing.NT
    act = s.actuator
    advance(s, 0.0)
    assert s.receive_datagram(P.encode(ctrl(0), KEY), 0.01) is not None
    assert act.source == "actual"
    advance(s, NT)
    before = (act.value, act.source, act.stored)
    # a later copy for period 0 (late), a period not yet begun (early): neither is applied
    assert s.receive_datagram(P.encode(ctrl(1, k=0), KEY), NT + 0.01) is None
    assert (act.value, act.source, act.stored) == before
    assert s.receive_datagram(P.encode(ctrl(2, k=7), KEY), NT + 0.02) is None
    assert (act.value, act.source, act.stored) == before
    st = local_stats(s, LoopFigures())
    assert st["rejected"] == {"early": 1, "late": 1}
    assert st["accepted"] == 1 and st["received"] == 3


def test_fail_safe_after_more_than_h_missing_packets_and_back_on_the_next_valid_one() -> None:
    s, lines = local("di-p", "zero")
    H, NT = s.config.horizon, s.config.timing.NT
    advance(s, 0.0)
    s.receive_datagram(P.encode(ctrl(0), KEY), 0.01)
    sources = []
    for k in range(1, H + 3):  # no control packet from period 1 on
        advance(s, k * NT)
        sources.append(s.actuator.source)
    assert sources == ["predicted"] * H + ["fallback"] * 2
    assert s.actuator.value == 0.0
    assert lines == [
        f"dualrate local: k={H + 1} t={(H + 1) * NT:.3f}: fallback 'zero' (no control "
        f"packet or estimate: more than H={H} control packets missing)"
    ]
    s.receive_datagram(P.encode(ctrl(1, k=H + 2), KEY), (H + 2) * NT + 0.01)
    assert s.actuator.source == "actual"
    assert "leaves fallback 'zero' (source actual)" in lines[-1] and f"k={H + 2} " in lines[-1]
    st = local_stats(s, LoopFigures())
    assert st["fallback_changes"] == [
        {"k": H + 1, "change": "enter"},
        {"k": H + 2, "change": "leave"},
    ]
    # two actions a period (N = 2): period 0 starts on the primer's estimate, its packet and
    # tick are actual; 1..H on the estimates; H+1 and the start of H+2 on the fallback
    assert st["applied"] == {"actual": 3, "predicted": 2 * H + 1, "fallback": 3}


# -- sessions after restarts, in memory ----------------------------------------------------


def test_packets_of_an_old_session_are_refused_after_a_restart() -> None:
    """Remote restart (R1 -> R2): R1's genuine control packets replayed to the local are
    refused. Local restart (L1 -> L2): L1's genuine measurements replayed to the remote are
    refused. Only their session is old."""
    sc = load_scenario("experiment")
    l1, plant = local_session(sc, duration=4.0, session_id=100)
    link = Link(l1, remote_session(sc, session_id=200), plant)
    link.run(until=2.0 - 0.01)  # periods 0..9 with R1
    old_rl = list(link.sent["rl"])
    r2 = link.remote = remote_session(sc, session_id=300)
    link.run(until=3.0 - 0.01)
    for data in old_rl:
        link.inject("local", data, at=3.0 - 0.005)
    st1 = link.run().stats
    assert len(old_rl) == 10
    assert st1["rejected"] == {"old-session": 10} and st1["sessions"] == 2
    assert st1["sources"] == {"actual": 20}  # the switch of remotes costs nothing here
    l2, plant2 = local_session(sc, duration=2.0, session_id=150)  # a newer session than L1's
    link2 = Link(l2, r2, plant2, origin=5.0)
    link2.run(until=6.0 - 0.01)
    for data in link.sent["lr"]:
        link2.inject("remote", data, at=6.0 - 0.005)
    st2 = link2.run().stats
    assert r2.channel.stats.rejected == {"old-session": 20}
    assert r2.counts["replaced"] == 1 and st2["sources"] == {"actual": 10}


# -- a hostile link, in memory -------------------------------------------------------------


def test_duplicates_reorders_and_corruptions_are_refused_as_the_relay_decided() -> None:
    """The relay's impairers between the sessions (25 % duplicates, 15 % reordered, 20 %
    corrupted, the scenario's losses): each receiver refuses exactly what the decisions
    imply, and each reordered datagram is ``late``."""
    sc = load_scenario("experiment")
    imps = link_impairments(sc, duplicate=25, reorder=15, corrupt=20)
    local, plant = local_session(sc, duration=30.0)
    remote = remote_session(sc)
    link = Link(
        local, remote, plant, lr=Impairer(imps["lr"], "lr", 3), rl=Impairer(imps["rl"], "rl", 3)
    )
    st = link.run().stats
    rs = remote.stats()
    for side, stats, direction in (("local", st, "rl"), ("remote", rs, "lr")):
        records = [d.record() for d in link.decisions[direction]]
        want = expected_refusals(records, direction, stats["received"])
        assert refusals(stats) == {k: want[k] for k in ("corrupt", "replay", "intact")}, side
        assert stats["rejected"].get("late", 0) == want["reordered"], side
        assert min(want.values()) > 0, "each kind should occur at this seed"
        assert set(stats["rejected"]) <= CORRUPTION | {"replay", "late"}, side
    assert st["accepted"] == st["packets"]["applied_rl"] == st["periods"] - st["rl_lost"]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=700), max_size=20))
def test_any_bytes_give_a_packet_or_rejected_and_nothing_else(datagrams: list[bytes]) -> None:
    g = channel()
    for data in datagrams:
        try:
            g.accept(data)
        except Rejected:
            pass
    assert g.stats.received == len(datagrams)
    assert g.stats.accepted + sum(g.stats.rejected.values()) == len(datagrams)
