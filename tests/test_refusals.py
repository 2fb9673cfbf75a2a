"""Peers that refuse a mismatch, in memory: a local and a remote that disagree (fingerprint,
key) end in one reason, within 2 NT of the first refused measurement.

The processes' side (one stderr line, exit 2, a duplicate plant id, keygen, the key file's
mode) is in ``test_refusals_loopback.py``.
"""

from __future__ import annotations

import dataclasses

import pytest

from dualrate.runtime import protocol as P
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.impairment import Impairer, Impairment
from dualrate.runtime.remote_session import RemoteSession
from dualrate.runtime.tags import TAG_SIZE
from dualrate.scenarios import load_scenario
from dualrate.strategies import get
from inmemory import KEY, Link, local_session, remote_session


def within_two_periods(st: dict) -> None:
    """The local closed at most the first refused period and the next one."""
    ref = st["refusal"]
    assert ref is not None and st["periods"] <= ref["k"] + 2, (st["periods"], ref)


@pytest.mark.parametrize(
    ("remote_H", "remote_strategy", "reason"),
    [
        (8, "di-p", "remote refuses: H: remote 8, local 3"),
        (None, "dd-p", "remote refuses: strategy: remote dd-p, local di-p"),
    ],
)
def test_a_remote_that_disagrees_refuses_and_the_local_names_the_field(
    remote_H: int | None, remote_strategy: str, reason: str
) -> None:
    sc = load_scenario("experiment")
    cfg = sc.config if remote_H is None else dataclasses.replace(sc.config, H=remote_H)
    lines: list[str] = []
    remote = RemoteSession(
        sc.system(config=cfg),
        get(remote_strategy),
        KEY,
        wait_lr=0.08,
        session_id=200,
        log=lines.append,
    )
    local, plant = local_session(sc, "di-p", duration=10.0)
    st = Link(local, remote, plant).run().stats
    assert st["refusal"] == {"k": 0, "arrived_k": 0, "reason": reason}
    within_two_periods(st)
    assert st["periods"] == 1  # it stops at the next event: the tick of period 0
    assert st["packets"]["recv_rl"] == 0 and st["fallback_changes"] == []
    rs = remote.stats()
    assert rs["plants"] == {} and rs["refused"] == {"mismatch": 1, "owned": 0}
    assert rs["rejected"] == {"mismatch": 1}
    assert len(lines) == 1 and lines[0].startswith(
        "dualrate remote: refuses plant 1 session 100 at 10.0.0.1:4000: its fingerprint differs"
    )


def test_every_field_of_the_fingerprint_is_named() -> None:
    fp = Fingerprint(P.VERSION, "di-p", "state", 2, 3, 2, 0.1, 0.001)
    changes = {
        "version": 2,
        "strategy": "dd-np",
        "sensing": "output",
        "order": 3,
        "H": 8,
        "N": 4,
        "T": 0.05,
        "t": 0.0005,
    }
    assert set(changes) == {f.name for f in dataclasses.fields(Fingerprint)}
    for name, value in changes.items():
        other = dataclasses.replace(fp, **{name: value})
        assert other.digest != fp.digest
        got = fp.differs(Fingerprint.decode(other.encode()))
        assert got == f"{name}: remote {value}, local {getattr(fp, name)}"
    assert fp.differs(fp) is None


@pytest.mark.parametrize(("local_key", "remote_key"), [(KEY, bytes(32)), (KEY, None), (None, KEY)])
def test_a_wrong_key_is_named_on_both_sides(
    local_key: bytes | None, remote_key: bytes | None
) -> None:
    """The remote cannot authenticate the local's measurements: it counts them and tells the
    local so, without a tag (the local cannot hold its key), with the digest of what it got;
    the local, never answered, finds its own measurement in it and stops."""
    sc = load_scenario("experiment")
    lines: list[str] = []
    remote = RemoteSession(
        sc.system(), get("di-p"), remote_key, wait_lr=0.08, session_id=200, log=lines.append
    )
    local, plant = local_session(sc, duration=10.0, key=local_key)
    st = Link(local, remote, plant).run().stats
    reason = "remote refuses: authentication failed on 1 datagram: wrong key?"
    assert st["refusal"] == {"k": 0, "arrived_k": 0, "reason": reason}
    within_two_periods(st)
    assert st["periods"] == 1  # the notice answers period 0's measurement
    rs = remote.stats()
    assert rs["authentication_failed"] == 1 and rs["accepted"] == 0
    assert lines == [
        "dualrate remote: authentication failed on datagrams from 10.0.0.1:4000: wrong key?"
    ]


def test_a_forged_notice_does_not_stop_a_running_loop() -> None:
    """The notice has no tag, so anyone can send one: a local that has had a valid control
    packet ignores it (and counts it refused)."""
    sc = load_scenario("experiment")
    local, plant = local_session(sc, duration=4.0)
    link = Link(local, remote_session(sc), plant)
    link.run(until=1.0 - 0.01)
    forged = P.Datagram.refused(
        plant_id=1,
        session=200,
        seq=99,
        k=5,
        sent_at=0.0,
        refusal=P.Refusal(P.REFUSE_AUTH, 100, 1000),
    )
    for _ in range(3):
        link.inject("local", P.encode(forged, None), at=1.0)
    st = link.run().stats
    assert st["refusal"] is None and st["periods"] == 20 and st["sources"] == {"actual": 20}
    assert st["rejected"] == {"insecure": 3}


def test_corruption_on_a_working_link_is_not_a_wrong_key() -> None:
    """A corrupted measurement from an address that also sent valid ones fails its tag: the
    remote counts it refused, but sends no notice and blames no key."""
    sc = load_scenario("experiment")
    lines: list[str] = []
    remote = RemoteSession(
        sc.system(), get("di-p"), KEY, wait_lr=0.08, session_id=200, log=lines.append
    )
    local, plant = local_session(sc, duration=2.0)
    link = Link(local, remote, plant)
    link.run(until=0.5)
    bad = bytearray(link.sent["lr"][-1])
    bad[-1] ^= 1
    link.inject("remote", bytes(bad), at=0.55)
    st = link.run().stats
    assert st["refusal"] is None and st["sources"] == {"actual": 10}
    rs = remote.stats()
    assert rs["rejected"] == {"tag": 1} and rs["authentication_failed"] == 0 and lines == []


def test_a_refused_session_gets_a_bounded_number_of_answers() -> None:
    """Replays of an old session's measurements are refused each time, answered 8 times."""
    from dualrate.runtime.refusals import ANSWERS

    sc = load_scenario("experiment")
    local, plant = local_session(sc, duration=2.0, session_id=100)
    link = Link(local, remote_session(sc), plant)
    link.run()
    old = link.sent["lr"]
    remote = link.remote
    assert remote is not None
    l2, plant2 = local_session(sc, duration=2.0, session_id=150)
    link2 = Link(l2, remote, plant2, origin=5.0)
    link2.run(until=6.0)
    out = []
    for data in old:  # L1's 10 genuine measurements, replayed to the remote
        remote.receive_datagram(data, ("10.0.0.9", 1), now=6.0)
        out += remote.datagrams_to_send(6.0)
    assert remote.channel.stats.rejected == {"old-session": 10}
    assert len(out) == ANSWERS and {a for _, a in out} == {("10.0.0.9", 1)}
    assert all(len(d) == P.HEADER_SIZE + 14 + TAG_SIZE for d, _ in out)  # no fields
    assert link2.run().stats["refusal"] is None


class FirstCorrupted(Impairer):
    """Flips a bit of the first ``n`` datagrams (in the payload: the header stays readable)."""

    def __init__(self, n: int) -> None:
        super().__init__(Impairment(), "lr", seed=0)
        self.left = n

    def process(self, data: bytes, now: float):  # type: ignore[no-untyped-def]
        if self.left > 0:
            self.left -= 1
            data = data[:60] + bytes([data[60] ^ 1]) + data[61:]
        return super().process(data, now)


def test_measurements_corrupted_before_any_answer_are_not_a_wrong_key() -> None:
    """The first three measurements fail their tag at the remote, which has heard nothing valid
    from the address yet: it sends its notices, but their digests are not of what the local
    sent, so the local runs on; once a valid one comes, the remote blames no key."""
    sc = load_scenario("experiment")
    lines: list[str] = []
    remote = RemoteSession(
        sc.system(), get("di-p"), KEY, wait_lr=0.08, session_id=200, log=lines.append
    )
    local, plant = local_session(sc, duration=4.0)
    st = Link(local, remote, plant, lr=FirstCorrupted(3)).run().stats
    assert st["refusal"] is None and st["periods"] == 20
    assert st["rejected"] == {"insecure": 3}  # the three notices, not taken
    assert st["sources"]["actual"] == 17
    rs = remote.stats()
    assert rs["rejected"] == {"tag": 3} and rs["authentication_failed"] == 0
    assert len(lines) == 1  # the first failure from the address is logged when it happens


def test_a_fingerprint_corrupted_on_an_insecure_link_stops_nothing() -> None:
    """Without a key a flipped fingerprint byte goes unnoticed on the way: the remote refuses
    that measurement (an unknown session: it answers with its fields; a session it serves: it
    drops it), and the local, whose fingerprint the remote's fields equal, runs on."""
    sc = load_scenario("experiment")
    remote = remote_session(sc, key=None)
    local, plant = local_session(sc, duration=2.0, key=None)

    class Flip(FirstCorrupted):
        def process(self, data: bytes, now: float):  # type: ignore[no-untyped-def]
            self.seen = getattr(self, "seen", 0) + 1
            if self.seen in (1, 6):  # periods 0 and 5
                i = P.HEADER_SIZE  # the fingerprint's first byte
                data = data[:i] + bytes([data[i] ^ 1]) + data[i + 1 :]
            return Impairer.process(self, data, now)

    st = Link(local, remote, plant, lr=Flip(0)).run().stats
    assert st["refusal"] is None and st["periods"] == 10
    rs = remote.stats()
    assert rs["rejected"] == {"mismatch": 2} and rs["refused"]["mismatch"] == 1  # period 0
    # 8 answers, the estimated packet of period 5 after the waiting time, the refusal of 0
    assert st["received"] == 8 + 1 + 1 == st["accepted"]
    assert st["sources"] == {"predicted": 1, "actual": 9}
