"""Wire protocol and black channel: round trips, and any byte string is a packet or one error."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualrate.runtime import protocol as P
from dualrate.runtime.blackchannel import BlackChannel, Rejected, ReplayWindow, new_session
from dualrate.runtime.tags import TAG_SIZE, tag

KEY = bytes(range(32))
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
u32 = st.integers(0, 2**32 - 1)

pieces = st.tuples(
    st.lists(st.integers(1, P.MAX_PIECE_N), unique=True, max_size=P.MAX_PIECES - 1),
    st.lists(finite, min_size=P.MAX_PIECES, max_size=P.MAX_PIECES),
).map(lambda nu: tuple(zip([0, *sorted(nu[0])], nu[1], strict=False)))
"""Valid applied pieces: n from 0, increasing; up to MAX_PIECES of them."""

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
    applied=st.one_of(st.just(()), pieces),
    fingerprint=st.binary(min_size=P.FINGERPRINT_SIZE, max_size=P.FINGERPRINT_SIZE),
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
refusals = st.builds(
    P.Datagram.refused,
    plant_id=u32,
    session=st.integers(0, 2**64 - 1),
    seq=u32,
    k=st.integers(-(2**31), 2**31 - 1),
    sent_at=finite,
    refusal=st.builds(
        P.Refusal,
        reason=st.integers(0, 255),
        session=st.integers(0, 2**64 - 1),
        count=u32,
        fields=st.binary(max_size=P.MAX_FIELDS),
    ),
)
packets = st.one_of(measurements, controls, refusals)


@given(packets, st.sampled_from([KEY, None]))
def test_round_trip(d: P.Datagram, key: bytes | None) -> None:
    back = P.decode(P.encode(d, key), key)
    assert back.insecure == (key is None)
    assert (back.direction, back.plant_id, back.session, back.seq, back.k) == (
        d.direction,
        d.plant_id,
        d.session,
        d.seq,
        d.k,
    )
    assert back.x == d.x and back.u_pi == d.u_pi and back.measured == d.measured
    assert back.applied == d.applied
    assert back.fingerprint == d.fingerprint and back.refusal == d.refusal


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
            "direction",
            "length",
            "insecure",
            "secure",
            "tag",
            "value",
            "applied",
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


# The bytes of protocol version 3 (a measurement of each sensing with a key, a control packet
# without, a refusal with a key): a change of the encoder that changes them changes the wire
# format. Version 3 put the fingerprint (here 0011..77) before y, and added the refusal.
FP = bytes.fromhex("0011223344556677")
WIRE_MEASUREMENT = (
    "445203010000000000070123456789abcdef0000002afffffffd3ff8000000000000001122334455667"
    "73f847ae147ae147b3fc000000000000002003f847ae147ae147bbfd00000000000003679f4676e1c7d9"
    "715a1a69eb95909b1"
)
WIRE_OUTPUT_MEASUREMENT = (
    "445203010000000000070123456789abcdef0000002bfffffffe3ffb333333333333001122334455667"
    "73f847ae147ae147b3fc0000000000000000200003fe000000000000000283fc0000000000000e234ffe"
    "ae31ef08304a0b9d1c2d550b6"
)
WIRE_CONTROL = (
    "44520302000300000007000000000000006300000001000000033fe8000000000000023fe00000000000"
    "00bfd000000000000000000000000000000000000000000000"
)
WIRE_REFUSAL = (
    "44520303000000000007000000000000006300000002000000033fe8000000000000010123456789abcd"
    "ef0000000003036162d2116cf32e544e58e55ba1c84891dd06"
)


def test_the_wire_format_is_version_3_byte_for_byte() -> None:
    """92 bytes for a state measurement (2 states), 96 for an output measurement with two
    pieces, 67 for a control packet with H = 1, 67 for a refusal with 3 bytes of fields."""
    m = P.Datagram.measurement(
        plant_id=7,
        session=0x0123456789ABCDEF,
        seq=42,
        k=-3,
        sent_at=1.5,
        y=0.01,
        x=(0.01, -0.25),
        u_last=0.125,
        fingerprint=FP,
    )
    o = P.Datagram.measurement(
        plant_id=7,
        session=0x0123456789ABCDEF,
        seq=43,
        k=-2,
        sent_at=1.7,
        y=0.01,
        x=(),
        u_last=0.125,
        applied=((0, 0.5), (40, 0.125)),
        fingerprint=FP,
    )
    c = P.Datagram.control(
        plant_id=7, session=99, seq=1, k=3, sent_at=0.75, u_pi=(0.5, -0.25), measured=True
    )
    refusal = P.Refusal(P.REFUSE_MISMATCH, 0x0123456789ABCDEF, 0, b"\x03ab")
    r = P.Datagram.refused(plant_id=7, session=99, seq=2, k=3, sent_at=0.75, refusal=refusal)
    assert P.encode(m, KEY).hex() == WIRE_MEASUREMENT
    assert P.encode(o, KEY).hex() == WIRE_OUTPUT_MEASUREMENT
    assert P.encode(c, None).hex() == WIRE_CONTROL
    assert P.encode(r, KEY).hex() == WIRE_REFUSAL
    assert [len(w) // 2 for w in (WIRE_MEASUREMENT, WIRE_OUTPUT_MEASUREMENT)] == [92, 96]
    assert P.decode(bytes.fromhex(WIRE_MEASUREMENT), KEY) == P.Datagram(
        P.MEASUREMENT,
        7,
        0x0123456789ABCDEF,
        42,
        -3,
        1.5,
        0,
        0.01,
        0.125,
        (0.01, -0.25),
        fingerprint=FP,
    )
    assert P.decode(bytes.fromhex(WIRE_OUTPUT_MEASUREMENT), KEY).applied == o.applied
    assert P.decode(bytes.fromhex(WIRE_REFUSAL), KEY).refusal == refusal


@pytest.mark.parametrize("version", [1, 2])
def test_an_older_version_is_refused_as_version(version: int) -> None:
    raw = bytearray.fromhex(WIRE_MEASUREMENT)
    raw[2] = version
    with pytest.raises(P.ProtocolError, match="version"):
        P.decode(bytes(raw), KEY)


def test_the_direction_byte_is_checked_after_the_tag() -> None:
    """A corrupted direction byte is a ``tag`` refusal; ``direction`` is left for an intact
    datagram of no known direction (only a sender with the key can make one)."""
    raw = bytearray(
        P.encode(
            P.Datagram.measurement(
                plant_id=1, session=1, seq=0, k=0, sent_at=0.0, y=0.0, x=(), u_last=0.0
            ),
            KEY,
        )
    )
    raw[3] = 4  # the direction byte
    with pytest.raises(P.ProtocolError, match="tag"):
        P.decode(bytes(raw), KEY)
    msg = bytes(raw[:-TAG_SIZE])
    with pytest.raises(P.ProtocolError, match="direction"):
        P.decode(msg + tag(KEY, msg), KEY)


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


def output_meas(applied: tuple[tuple[int, float], ...] = ((0, 0.5), (40, 0.125))) -> bytearray:
    """An insecure output measurement (no tag protects it): its bytes may be rewritten."""
    d = P.Datagram.measurement(
        plant_id=1, session=1, seq=0, k=0, sent_at=0.0, y=0.0, x=(), u_last=0.0, applied=applied
    )
    return bytearray(P.encode(d, None))


COUNT = P.HEADER_SIZE + P.FINGERPRINT_SIZE + 17  # the byte np of the measurement payload
PIECE = COUNT + 1  # the first piece: n (uint16) then u (float64)


@pytest.mark.parametrize("count", [0, 1, 3, P.MAX_PIECES, 255])
def test_a_rewritten_piece_count_is_refused_as_length(count: int) -> None:
    raw = output_meas()
    raw[COUNT] = count
    with pytest.raises(P.ProtocolError, match="length"):
        P.decode(bytes(raw), None)


def test_more_pieces_than_the_limit_are_refused_as_length() -> None:
    """A consistent datagram with MAX_PIECES + 1 pieces (no encoder makes one)."""
    raw = output_meas(((0, 0.0),))
    n = P.MAX_PIECES + 1
    raw[COUNT] = n
    body = b"".join(struct.pack("!Hd", i, 0.0) for i in range(n))
    raw = raw[:PIECE] + body + bytes(TAG_SIZE)
    with pytest.raises(P.ProtocolError, match="length"):
        P.decode(bytes(raw), None)


@pytest.mark.parametrize(
    ("offset", "fmt", "value", "reason"),
    [
        (0, "!H", 5, "applied"),  # the first piece does not start the period
        (10, "!H", 0, "applied"),  # the second does not come after the first
        (10, "!H", 0xFFFF, "ok"),  # after the first: only the receiver knows L N
        (2, "!d", math.nan, "value"),
        (12, "!d", math.inf, "value"),
    ],
)
def test_a_rewritten_piece_is_refused_with_a_reason(
    offset: int, fmt: str, value: float, reason: str
) -> None:
    raw = output_meas()
    struct.pack_into(fmt, raw, PIECE + offset, value)
    if reason == "ok":
        assert P.decode(bytes(raw), None).applied[1][0] == 0xFFFF
        return
    with pytest.raises(P.ProtocolError, match=reason):
        P.decode(bytes(raw), None)


def test_the_black_channel_refuses_a_piece_past_the_period() -> None:
    """``n`` must stay below ``L N`` (the receiver's timing), else ``applied``."""
    g = BlackChannel(None, P.MEASUREMENT, steps_per_period=200)
    ok = P.Datagram.measurement(
        plant_id=1,
        session=1,
        seq=0,
        k=0,
        sent_at=0.0,
        y=0.0,
        x=(),
        u_last=0.0,
        applied=((0, 0.1), (199, 0.2)),
    )
    assert g.accept(P.encode(ok, None)).applied == ((0, 0.1), (199, 0.2))
    bad = dataclasses.replace(ok, seq=1, applied=((0, 0.1), (200, 0.2)))
    with pytest.raises(Rejected, match="applied"):
        g.accept(P.encode(bad, None))
    assert g.stats.rejected == {"applied": 1} and g.stats.accepted == 1


def test_the_encoder_refuses_pieces_the_format_cannot_carry() -> None:
    with pytest.raises(ValueError, match="applied"):
        P.encode(
            P.Datagram.measurement(
                plant_id=1,
                session=1,
                seq=0,
                k=0,
                sent_at=0.0,
                y=0.0,
                x=(),
                u_last=0.0,
                applied=tuple((i, 0.0) for i in range(P.MAX_PIECES + 1)),
            ),
            None,
        )
    with pytest.raises(ValueError, match="applied"):
        P.encode(
            P.Datagram.measurement(
                plant_id=1,
                session=1,
                seq=0,
                k=0,
                sent_at=0.0,
                y=0.0,
                x=(),
                u_last=0.0,
                applied=((0, 0.0), (P.MAX_PIECE_N + 1, 0.0)),
            ),
            None,
        )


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
