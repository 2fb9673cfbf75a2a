"""Wire format of the UDP runtime: versioned, binary (``struct``), authenticated.

Every datagram is ``header || payload || tag`` in network byte order: the header
(``magic``, ``version``, ``direction``, ``flags``, ``plant_id``, ``session``, ``seq``, ``k``,
``sent_at``: :data:`_HEADER`), a measurement's, control packet's or refusal's payload, and a
16-byte HMAC-SHA256 tag (zeros, with the insecure flag, when no key is used). The fields,
their types and sizes are tabled in ``docs/protocol.md``.

:func:`decode` turns any byte string into a :class:`Datagram` or raises
:class:`ProtocolError` (with a ``reason``), and never anything else.

Examples
--------
>>> key = bytes(32)
>>> m = Datagram.measurement(plant_id=7, session=1, seq=0, k=3, sent_at=0.6, y=0.01,
...                          x=(0.01, 0.0), u_last=0.1)
>>> d = decode(encode(m, key), key)
>>> (d.direction, d.plant_id, d.k, d.x)
(1, 7, 3, (0.01, 0.0))
>>> m = Datagram.measurement(plant_id=7, session=1, seq=1, k=4, sent_at=0.8, y=0.012, x=(),
...                          u_last=0.2, applied=((0, 0.1), (40, 0.2)))
>>> decode(encode(m, key), key).applied
((0, 0.1), (40, 0.2))
>>> len(encode(m, key))
96
"""

from __future__ import annotations

import hmac
import math
import struct
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

from dualrate.runtime.tags import TAG_SIZE, tag

MAGIC = b"DR"
VERSION = 3
"""Version 3: the measurement carries the loop's fingerprint, and the remote may answer with a
refusal (version 2: the applied pieces of output sensing)."""
MEASUREMENT = 1
"""Direction of a measurement: local -> remote (the lr link)."""
CONTROL = 2
"""Direction of a control packet: remote -> local (the rl link)."""
REFUSAL = 3
"""Direction of a refusal: remote -> local, in answer to a measurement it does not obey."""
REFUSE_MISMATCH = 1
"""Refusal reason: the measurement's fingerprint differs from the remote's."""
REFUSE_OWNED = 2
"""Refusal reason: the plant id is owned by another, live session."""
REFUSE_AUTH = 3
"""Refusal reason: the remote failed to authenticate ``count`` datagrams from this address
(sent without a tag: the sender cannot hold the remote's key)."""
FINGERPRINT_SIZE = 8
MAX_FIELDS = 64
"""Bytes of fingerprint fields a refusal may carry."""
FLAG_MEASURED = 0x1
FLAG_INSECURE = 0x2
KEY_SIZE = 32
MAX_STATES = 16
MAX_ACTIONS = 64
MAX_PIECES = 32
"""Applied pieces a measurement may carry: a period has at most ``N + 2`` instants at which
the action changes (start, ``N - 1`` fast ticks, the packet, the DD waiting time)."""
MAX_PIECE_N = 0xFFFF
"""Largest ``n`` (basic periods from the period start) a piece can carry (uint16)."""

_HEADER = struct.Struct("!2sBBHIQIid")
_MEAS = struct.Struct(f"!{FINGERPRINT_SIZE}sddBB")
_REFUSAL = struct.Struct("!BQIB")
_PIECE = struct.Struct("!Hd")
_CTRL = struct.Struct("!B")
HEADER_SIZE = _HEADER.size
_PAYLOADS = (_MEAS.size + 8 * MAX_STATES + _PIECE.size * MAX_PIECES, _CTRL.size + 8 * MAX_ACTIONS)
MAX_SIZE = HEADER_SIZE + max(*_PAYLOADS, _REFUSAL.size + MAX_FIELDS) + TAG_SIZE


class ProtocolError(ValueError):
    """A datagram that is not a valid packet; ``reason`` is a short machine-readable word."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


@dataclass(frozen=True)
class Refusal:
    """Why the remote does not obey a measurement (the payload of a :data:`REFUSAL`).

    Attributes
    ----------
    reason : int
        :data:`REFUSE_MISMATCH`, :data:`REFUSE_OWNED` or :data:`REFUSE_AUTH`.
    session : int
        The local session refused (a refusal for another session is not the receiver's).
    count : int
        :data:`REFUSE_AUTH`: datagrams from the local's address that failed authentication.
    fields : bytes
        The remote's fingerprint fields (:meth:`Fingerprint.encode
        <dualrate.runtime.fingerprint.Fingerprint.encode>`), for the local to name the field
        that differs.
    """

    reason: int
    session: int
    count: int = 0
    fields: bytes = b""


@dataclass(frozen=True)
class Datagram:
    """A decoded packet of either direction.

    Attributes
    ----------
    direction : int
        :data:`MEASUREMENT` (local -> remote) or :data:`CONTROL` (remote -> local).
    plant_id, session, seq, k : int
        Header fields (see the module docstring).
    sent_at : float
        Sender's clock, s.
    flags : int
        Header flags.
    y, u_last : float
        Measurement: output and action in force at ``k NT``.
    x : tuple of float
        Measurement: sensed state (empty with output sensing).
    applied : tuple of (int, float)
        Measurement: what the actuator applied over the previous period, pieces ``(n, u)``
        (:attr:`dualrate.messages.Measurement.applied`; empty with state sensing).
    u_pi : tuple of float
        Control: ``u_PI,k`` and the H estimates.
    fingerprint : bytes
        Measurement: :data:`FINGERPRINT_SIZE` bytes, the digest of what the remote must agree
        on (:class:`~dualrate.runtime.fingerprint.Fingerprint`).
    refusal : Refusal or None
        Refusal: why.
    """

    direction: int
    plant_id: int
    session: int
    seq: int
    k: int
    sent_at: float
    flags: int = 0
    y: float = 0.0
    u_last: float = 0.0
    x: tuple[float, ...] = ()
    u_pi: tuple[float, ...] = ()
    applied: tuple[tuple[int, float], ...] = ()
    fingerprint: bytes = bytes(FINGERPRINT_SIZE)
    refusal: Refusal | None = None

    @property
    def measured(self) -> bool:
        """Control packet built from an arrived measurement."""
        return bool(self.flags & FLAG_MEASURED)

    @property
    def insecure(self) -> bool:
        """Sent without a key."""
        return bool(self.flags & FLAG_INSECURE)

    @classmethod
    def measurement(
        cls,
        *,
        plant_id: int,
        session: int,
        seq: int,
        k: int,
        sent_at: float,
        y: float,
        x: tuple[float, ...],
        u_last: float,
        applied: tuple[tuple[int, float], ...] = (),
        fingerprint: bytes = bytes(FINGERPRINT_SIZE),
    ) -> Datagram:
        """A measurement packet."""
        pieces = tuple((int(n), float(u)) for n, u in applied)
        fields = (plant_id, session, seq, k, sent_at, 0, y, u_last, tuple(x), (), pieces)
        return cls(MEASUREMENT, *fields, fingerprint)

    @classmethod
    def control(
        cls,
        *,
        plant_id: int,
        session: int,
        seq: int,
        k: int,
        sent_at: float,
        u_pi: tuple[float, ...],
        measured: bool,
    ) -> Datagram:
        """A control packet."""
        flags = FLAG_MEASURED if measured else 0
        return cls(CONTROL, plant_id, session, seq, k, sent_at, flags, u_pi=tuple(u_pi))

    @classmethod
    def refused(
        cls, *, plant_id: int, session: int, seq: int, k: int, sent_at: float, refusal: Refusal
    ) -> Datagram:
        """A refusal of the measurement of period ``k`` (``session``: the remote's)."""
        return cls(REFUSAL, plant_id, session, seq, k, sent_at, refusal=refusal)


def encode(d: Datagram, key: bytes | None) -> bytes:
    """Serialise and authenticate (``key=None``: insecure, zero tag)."""
    flags = d.flags & ~FLAG_INSECURE
    if key is None:
        flags |= FLAG_INSECURE
    head = _HEADER.pack(
        MAGIC, VERSION, d.direction, flags, d.plant_id, d.session, d.seq, d.k, d.sent_at
    )
    if d.direction == MEASUREMENT:
        if len(d.fingerprint) != FINGERPRINT_SIZE:
            raise ValueError(f"fingerprint: must be {FINGERPRINT_SIZE} bytes")
        if len(d.x) > MAX_STATES:
            raise ValueError("x: too many states")
        if len(d.applied) > MAX_PIECES:
            raise ValueError(f"applied: at most {MAX_PIECES} pieces")
        if not all(0 <= n <= MAX_PIECE_N for n, _ in d.applied):
            raise ValueError(f"applied: each n must be in 0..{MAX_PIECE_N}")
        body = b"".join(
            [
                _MEAS.pack(d.fingerprint, d.y, d.u_last, len(d.x), len(d.applied)),
                struct.pack(f"!{len(d.x)}d", *d.x),
                *(_PIECE.pack(n, u) for n, u in d.applied),
            ]
        )
    elif d.direction == CONTROL:
        if not 1 <= len(d.u_pi) <= MAX_ACTIONS:
            raise ValueError("u_pi: need 1 to 64 actions")
        body = _CTRL.pack(len(d.u_pi)) + struct.pack(f"!{len(d.u_pi)}d", *d.u_pi)
    elif d.direction == REFUSAL:
        r = d.refusal
        if r is None or len(r.fields) > MAX_FIELDS:
            raise ValueError(f"refusal: required, with at most {MAX_FIELDS} bytes of fields")
        body = _REFUSAL.pack(r.reason, r.session, r.count, len(r.fields)) + r.fields
    else:
        raise ValueError("direction: must be MEASUREMENT, CONTROL or REFUSAL")
    msg = head + body
    return msg + (bytes(TAG_SIZE) if key is None else tag(key, msg))


def encode_control(
    *,
    plant_id: int,
    session: int,
    seq: int,
    k: int,
    sent_at: float,
    u_pi: tuple[float, ...],
    measured: bool,
    key: bytes | None,
) -> bytes:
    """The bytes of ``encode(Datagram.control(...), key)`` without building the datagram:
    the remote's answer to each measurement.

    >>> a = dict(plant_id=1, session=2, seq=3, k=4, sent_at=0.5, u_pi=(0.1, 0.2), measured=True)
    >>> encode_control(**a, key=bytes(32)) == encode(Datagram.control(**a), bytes(32))
    True
    """
    n = len(u_pi)
    if not 1 <= n <= MAX_ACTIONS:
        raise ValueError("u_pi: need 1 to 64 actions")
    flags = (FLAG_MEASURED if measured else 0) | (FLAG_INSECURE if key is None else 0)
    head = _HEADER.pack(MAGIC, VERSION, CONTROL, flags, plant_id, session, seq, k, sent_at)
    msg = head + _CTRL.pack(n) + _DOUBLES[n].pack(*u_pi)
    return msg + (bytes(TAG_SIZE) if key is None else tag(key, msg))


def decode(data: bytes, key: bytes | None) -> Datagram:
    """Parse and verify a datagram.

    With a ``key``, the tag must verify and an insecure packet is refused; with
    ``key=None`` only insecure packets are accepted. The direction byte is checked after
    the tag, so a corrupted one is a ``tag`` refusal and ``direction`` means an intact
    datagram of no known direction. Work is bounded by :data:`MAX_SIZE`.

    Raises
    ------
    ProtocolError
        ``reason`` is one of ``size``, ``magic``, ``version``, ``insecure``, ``secure``,
        ``tag``, ``direction``, ``length``, ``value``, ``applied`` (the pieces do not start
        at ``n = 0`` or their ``n`` do not increase).
    """
    if type(data) is not bytes:  # a socket gives bytes: the rest is converted once
        if not isinstance(data, bytearray | memoryview):
            raise ProtocolError("size", "not bytes")
        data = bytes(data)
    n = len(data)
    if n < HEADER_SIZE + TAG_SIZE + 1 or n > MAX_SIZE:
        raise ProtocolError("size", f"{n} bytes")
    head = _HEADER.unpack_from(data)
    magic, version, direction, flags, plant_id, session, seq, k, sent_at = head
    if magic != MAGIC:
        raise ProtocolError("magic")
    if version != VERSION:
        raise ProtocolError("version", str(version))
    msg, got = data[:-TAG_SIZE], data[-TAG_SIZE:]
    insecure = bool(flags & FLAG_INSECURE)
    if key is None:
        if not insecure:
            raise ProtocolError("secure", "authenticated packet but no key")
        if got != bytes(TAG_SIZE):
            raise ProtocolError("tag")
    else:
        if insecure:
            raise ProtocolError("insecure", "unauthenticated packet")
        if not hmac.compare_digest(got, tag(key, msg)):
            raise ProtocolError("tag")
    if direction not in (MEASUREMENT, CONTROL, REFUSAL):
        raise ProtocolError("direction", str(direction))
    off = HEADER_SIZE
    if direction == REFUSAL:
        if len(msg) < off + _REFUSAL.size:
            raise ProtocolError("length")
        reason, refused, count, nf = _REFUSAL.unpack_from(msg, off)
        off += _REFUSAL.size
        if nf > MAX_FIELDS or len(msg) != off + nf:
            raise ProtocolError("length")
        _finite(sent_at)
        r = Refusal(reason, refused, count, msg[off:])
        return Datagram(direction, plant_id, session, seq, k, sent_at, flags, refusal=r)
    if direction == CONTROL:
        (na,) = _CTRL.unpack_from(msg, off)
        off += _CTRL.size
        if not 1 <= na <= MAX_ACTIONS or len(msg) != off + 8 * na:
            raise ProtocolError("length")
        u = _DOUBLES[na].unpack_from(msg, off)
        _finite(sent_at, *u)
        return _datagram(
            direction, plant_id, session, seq, k, sent_at, flags, 0.0, 0.0, (), u, (),
            _NO_FINGERPRINT, None,
        )  # fmt: skip
    if len(msg) < off + _MEAS.size:
        raise ProtocolError("length")
    fp, y, u_last, nx, npc = _MEAS.unpack_from(msg, off)
    off += _MEAS.size
    if nx > MAX_STATES or npc > MAX_PIECES or len(msg) != off + 8 * nx + _PIECE.size * npc:
        raise ProtocolError("length")
    x = _DOUBLES[nx].unpack_from(msg, off)
    _finite(sent_at, y, u_last, *x)
    pieces: tuple[tuple[int, float], ...] = ()
    if npc:
        flat = _PIECES[npc].unpack_from(msg, off + 8 * nx)  # n0, u0, n1, u1, ...
        ns, us = flat[0::2], flat[1::2]
        _finite(*us)
        if ns[0] != 0 or any(b <= a for a, b in pairwise(ns)):
            raise ProtocolError("applied", "pieces must start at n = 0 and increase")
        pieces = tuple(zip(ns, us, strict=True))
    return _datagram(
        direction, plant_id, session, seq, k, sent_at, flags, y, u_last, x, (), pieces, fp, None
    )


_new, _set = object.__new__, object.__setattr__
_NO_FINGERPRINT = bytes(FINGERPRINT_SIZE)


def _datagram(*f: Any) -> Datagram:
    """``Datagram(*f)`` (all fourteen fields) for :func:`decode` in half the time: its
    ``__dict__`` given at once, not field by field as the frozen ``__init__`` does.

    >>> a = (MEASUREMENT, 1, 2, 3, 4, 0.5, 0, 0.1, 0.0, (0.2,), (), (), bytes(8), None)
    >>> d = _datagram(*a)
    >>> d == Datagram(*a), list(vars(d)) == list(Datagram.__dataclass_fields__)
    (True, True)
    """
    d = _new(Datagram)
    _set(d, "__dict__", {"direction": f[0], "plant_id": f[1], "session": f[2], "seq": f[3],
        "k": f[4], "sent_at": f[5], "flags": f[6], "y": f[7], "u_last": f[8], "x": f[9],
        "u_pi": f[10], "applied": f[11], "fingerprint": f[12], "refusal": f[13]})  # fmt: skip
    return d


def peek_header(data: bytes) -> tuple[int, int, int] | None:
    """``(plant_id, session, k)`` of a datagram's header, NOT authenticated, or ``None`` when
    it is no datagram of this protocol (size, magic, version). The remote uses it to answer a
    datagram that failed authentication (:data:`REFUSE_AUTH`)."""
    if not HEADER_SIZE + TAG_SIZE < len(data) <= MAX_SIZE:
        return None
    magic, version, _, _, plant_id, session, _, k, _ = _HEADER.unpack_from(data)
    return (plant_id, session, k) if magic == MAGIC and version == VERSION else None


_DOUBLES = [struct.Struct(f"!{n}d") for n in range(max(MAX_STATES, MAX_ACTIONS) + 1)]
"""``_DOUBLES[n]``: ``n`` big-endian doubles (the states of a measurement, a packet's actions)."""
_PIECES = [struct.Struct("!" + "Hd" * n) for n in range(MAX_PIECES + 1)]
"""``_PIECES[n]``: ``n`` pieces ``(n, u)`` in a row, each packed as :data:`_PIECE` (10 bytes)."""


def _finite(*values: float) -> None:
    if not all(map(math.isfinite, values)):
        raise ProtocolError("value", "non-finite number")
