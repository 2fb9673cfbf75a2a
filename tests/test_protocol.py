"""Wire protocol and black channel: round trips, and any byte string is a packet or one error."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.runtime import protocol as P
from dualrate.runtime.blackchannel import BlackChannel, Rejected, ReplayWindow, new_session

KEY = bytes(range(32))
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
u32 = st.integers(0, 2**32 - 1)

measurements = st.builds(
    P.Datagram.measurement,
    plant_id=u32,
    session=st.integers(0, 2**64 - 1),
    seq=u32,
    k=st.integers(-(2**31), 2**31 - 1),
    sent_at=finite,
    y=finite,
    x=st.lists(finite, max_size=P.MAX_STATES).map(tuple),
    u_last=finite,
)
controls = st.builds(
    P.Datagram.control,
    plant_id=u32,
    session=st.integers(0, 2**64 - 1),
    seq=u32,
    k=st.integers(-(2**31), 2**31 - 1),
    sent_at=finite,
    u_pi=st.lists(finite, min_size=1, max_size=P.MAX_ACTIONS).map(tuple),
    measured=st.booleans(),
)
packets = st.one_of(measurements, controls)


@given(packets, st.sampled_from([KEY, None]))
def test_round_trip(d: P.Datagram, key: bytes | None) -> None:
    back = P.decode(P.encode(d, key), key)
    assert back.insecure == (key is None)
    assert (back.kind, back.plant_id, back.session, back.seq, back.k) == (
        d.kind,
        d.plant_id,
        d.session,
        d.seq,
        d.k,
    )
    assert back.x == d.x and back.u_pi == d.u_pi and back.measured == d.measured


@settings(max_examples=500)
@given(st.binary(max_size=700), st.sampled_from([KEY, None]))
def test_random_bytes_give_a_packet_or_protocol_error(data: bytes, key: bytes | None) -> None:
    try:
        P.decode(data, key)
    except P.ProtocolError as exc:
        assert exc.reason in {
            "size",
            "magic",
            "version",
            "kind",
            "length",
            "insecure",
            "secure",
            "tag",
            "value",
        }


@settings(max_examples=300)
@given(packets, st.data())
def test_truncations_are_refused(d: P.Datagram, data: st.DataObject) -> None:
    raw = P.encode(d, KEY)
    cut = data.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(P.ProtocolError):
        P.decode(raw[:cut], KEY)


@settings(max_examples=300)
@given(packets, st.data())
def test_every_bit_flip_is_refused(d: P.Datagram, data: st.DataObject) -> None:
    raw = bytearray(P.encode(d, KEY))
    bit = data.draw(st.integers(0, 8 * len(raw) - 1))
    raw[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(P.ProtocolError):
        P.decode(bytes(raw), KEY)


def test_wrong_key_and_insecure_mixing() -> None:
    d = P.Datagram.control(
        plant_id=1, session=1, seq=0, k=0, sent_at=0.0, u_pi=(0.1,), measured=True
    )
    with pytest.raises(P.ProtocolError, match="tag"):
        P.decode(P.encode(d, KEY), bytes(32))
    with pytest.raises(P.ProtocolError, match="insecure"):
        P.decode(P.encode(d, None), KEY)
    with pytest.raises(P.ProtocolError, match="secure"):
        P.decode(P.encode(d, KEY), None)


def test_non_finite_values_are_refused() -> None:
    d = P.Datagram.control(
        plant_id=1, session=1, seq=0, k=0, sent_at=0.0, u_pi=(math.nan,), measured=True
    )
    with pytest.raises(P.ProtocolError, match="value"):
        P.decode(P.encode(d, KEY), KEY)


def meas(seq: int, session: int = 10, plant: int = 1) -> bytes:
    return P.encode(
        P.Datagram.measurement(
            plant_id=plant,
            session=session,
            seq=seq,
            k=seq,
            sent_at=0.0,
            y=0.0,
            x=(0.0,),
            u_last=0.0,
        ),
        KEY,
    )


def test_black_channel_counts_each_refusal() -> None:
    g = BlackChannel(KEY, P.MEASUREMENT)
    ctrl = P.encode(
        P.Datagram.control(
            plant_id=1, session=10, seq=0, k=0, sent_at=0.0, u_pi=(0.0,), measured=True
        ),
        KEY,
    )
    g.accept(meas(0))
    g.accept(meas(3))  # two lost: a gap of 2
    for bad, reason in (
        (meas(3), "replay"),
        (meas(2), "ok"),
        (ctrl, "direction"),
        (meas(4, session=9), "old-session"),
        (b"junk", "size"),
    ):
        if reason == "ok":
            g.accept(bad)
            continue
        with pytest.raises(Rejected, match=reason):
            g.accept(bad)
    assert g.stats.gaps == 1  # 1 and 2 skipped, then 2 arrived late
    assert g.stats.accepted == 3 and g.stats.received == 7
    assert g.stats.rejected == {"replay": 1, "direction": 1, "old-session": 1, "size": 1}


def test_restart_of_the_sender_is_followed() -> None:
    g = BlackChannel(KEY, P.MEASUREMENT, plant_id=1)
    for s in range(5):
        g.accept(meas(s, session=10))
    g.accept(meas(0, session=11))  # new session restarts its sequence numbers
    assert g.session_of(1) == 11
    with pytest.raises(Rejected, match="old-session"):
        g.accept(meas(5, session=10))
    with pytest.raises(Rejected, match="plant"):
        g.accept(meas(1, session=11, plant=2))


def test_window_refuses_packets_left_of_64() -> None:
    w = ReplayWindow()
    assert w.check_and_update(100) == "ok"
    assert w.check(37) == "ok" and w.check(36) == "old"  # 64 numbers: 37..100


def test_sessions_increase() -> None:
    a = new_session()
    assert new_session() >= a - 0xFFFF
    assert a >> 16 > 1_700_000_000_000  # ms since the epoch
