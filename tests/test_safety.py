"""The black channel's eight error kinds, one injection each, without sockets or the wall clock.

Each test injects one kind of communication error (IEC 61784-3) and shows it refused under
its reason and counted, before anything reaches a controller. The local side's own checks
(``late``/``early``, fail-safe) drive a :class:`LocalNode` by hand with an injected clock.
"""

from __future__ import annotations

import dataclasses
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.runtime import protocol as P
from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.clock import ScaledClock
from dualrate.runtime.local import LocalNode
from dualrate.runtime.plant_io import SimulatedPlant
from dualrate.scenarios import load_scenario
from dualrate.strategies import get

KEY = bytes(range(32))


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
    forged = P.encode(ctrl(1), KEY)[: -P.TAG_SIZE] + os.urandom(P.TAG_SIZE)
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
)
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


class NullSocket:
    def send(self, data: bytes) -> int:
        return len(data)


def local(strategy: str = "di-p", fallback: str = "hold") -> tuple[LocalNode, list[str]]:
    sc = load_scenario("experiment")
    cfg = dataclasses.replace(sc.config, fallback=fallback)
    lines: list[str] = []
    wall = [0.0]
    node = LocalNode(
        cfg,
        get(strategy),
        sc.model,
        sc.reference,
        SimulatedPlant(sc.plant()),
        NullSocket(),  # type: ignore[arg-type]
        KEY,
        ScaledClock(1.0, start=0.0, mono=lambda: wall[0]),
        plant_id=1,
        log=lines.append,
    )
    return node, lines


def begin(node: LocalNode, k: int) -> None:
    now = k * node.config.timing.NT
    node._close_period()
    node._apply(node.act.begin_period(k, now), now)
    node._cur = None


@pytest.mark.parametrize("strategy", ["di-p", "dd-p"])
def test_unacceptable_delay_a_control_packet_older_than_its_period_is_not_applied(
    strategy: str,
) -> None:
    node, _ = local(strategy)
    begin(node, 0)
    node._on_datagram(P.encode(ctrl(0), KEY))
    assert node.act.source == "actual"
    begin(node, 1)
    before = (node.act.value, node.act.source, node.act.stored)
    node._on_datagram(P.encode(ctrl(1, k=0), KEY))  # a later copy for period 0: late
    assert (node.act.value, node.act.source, node.act.stored) == before
    node._on_datagram(P.encode(ctrl(2, k=7), KEY))  # a period not yet begun: early
    assert (node.act.value, node.act.source, node.act.stored) == before
    st = node.report().stats
    assert st["rejected"] == {"early": 1, "late": 1}
    assert st["accepted"] == 1 and st["received"] == 3


def test_fail_safe_after_more_than_h_missing_packets_and_back_on_the_next_valid_one() -> None:
    node, lines = local("di-p", "zero")
    H = node.config.horizon
    begin(node, 0)
    node._on_datagram(P.encode(ctrl(0), KEY))
    sources = []
    for k in range(1, H + 3):  # no control packet from period 1 on
        begin(node, k)
        sources.append(node.act.source)
    assert sources == ["predicted"] * H + ["fallback"] * 2
    assert node.act.value == 0.0
    assert lines == [
        f"dualrate local: k={H + 1} t={(H + 1) * 0.2:.3f}: fallback 'zero' (no control "
        f"packet or estimate: more than H={H} control packets missing)"
    ]
    node._on_datagram(P.encode(ctrl(1, k=H + 2), KEY))
    assert node.act.source == "actual"
    assert "leaves fallback 'zero' (source actual)" in lines[-1] and f"k={H + 2} " in lines[-1]
    st = node.report().stats
    assert st["fallback_changes"] == [
        {"k": H + 1, "change": "enter"},
        {"k": H + 2, "change": "leave"},
    ]
    # period 0 starts on the primer's estimate; two packets applied as actual
    assert st["applied"] == {"actual": 2, "predicted": H + 1, "fallback": 2}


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
