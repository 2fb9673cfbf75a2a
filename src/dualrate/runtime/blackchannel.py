"""Black-channel safety layer: every received datagram is checked here before any controller.

The network is treated as a black channel (IEC 61784-3): nothing it delivers is trusted.
Each of the eight communication errors of the safety standards is detected and counted:

==================================  ===========================================================
error                               detection
==================================  ===========================================================
corruption                          the HMAC tag (``tag``), or a malformed packet (``size``...)
masquerade, insertion               the tag: a valid tag cannot be made without the key
addressing                          ``direction`` and ``plant_id`` inside the tagged header;
                                    at the remote, a new session on a plant id whose owner
                                    is live is ``owned`` (``owner_live``)
repetition, incorrect sequence      sequence number and an anti-replay window of 64 (RFC 4303)
loss                                sequence gaps (``gaps``: numbers still missing)
malformed content                   the decoder's bounds (``length``, ``value``, ``applied``)
                                    and, at the remote, each applied piece's ``n`` below
                                    ``L N`` (``applied``)
unacceptable delay                  a control packet for a period older than the actuator's
                                    current one is ``late`` and dropped (the predictions go on);
                                    at the remote, a measurement after its waiting time is ``late``
==================================  ===========================================================

Sessions: each process start draws a session id whose top 48 bits are the wall-clock start
time in ms and low 16 bits random (:func:`new_session`). A receiver follows a sender to a
*newer* session (a restart) and resets its window; packets of an older session are refused.
At the remote, ``owner_live`` says whether the session a plant id follows is still live (the
remote's rule: a measurement obeyed within ``LIVE_PERIODS``); a newer session of a live plant
id is then refused as ``owned`` instead of followed, so a second local cannot take a running
plant over.

Examples
--------
>>> from dualrate.runtime import protocol as P
>>> key = bytes(range(32))
>>> g = BlackChannel(key, expect_direction=P.MEASUREMENT)
>>> m = P.Datagram.measurement(plant_id=1, session=5, seq=0, k=0, sent_at=0.0, y=0.0,
...                            x=(0.0, 0.0), u_last=0.0)
>>> g.accept(P.encode(m, key)).k
0
>>> g.accept(P.encode(m, key))
Traceback (most recent call last):
    ...
dualrate.runtime.blackchannel.Rejected: replay
>>> g.stats.rejected
{'replay': 1}
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from dualrate.runtime import protocol as P

WINDOW = 64


class Rejected(Exception):
    """A datagram refused by the safety layer; ``reason`` names the check, ``datagram`` is
    the decoded datagram when it was refused after decoding (its tag verified)."""

    def __init__(self, reason: str, datagram: P.Datagram | None = None) -> None:
        self.reason = reason
        self.datagram = datagram
        super().__init__(reason)


def new_session() -> int:
    """A fresh session id: start time (ms, 48 bits) and 16 random bits, so later is larger."""
    ms = int(time.time() * 1000) & ((1 << 48) - 1)
    return (ms << 16) | int.from_bytes(os.urandom(2), "big")


@dataclass
class ReplayWindow:
    """Sliding anti-replay window over 32-bit sequence numbers (RFC 4303, section 3.4.3).

    >>> w = ReplayWindow()
    >>> [w.check_and_update(s) for s in (5, 5, 3, 7, 6, 100, 30)]
    ['ok', 'replay', 'ok', 'ok', 'ok', 'ok', 'old']
    """

    size: int = WINDOW
    top: int = -1
    bitmap: int = 0  # bit i set: top - i already received

    def check(self, seq: int) -> str:
        """``"ok"``, ``"replay"`` (seen) or ``"old"`` (left of the window)."""
        if seq > self.top:
            return "ok"
        off = self.top - seq
        if off >= self.size:
            return "old"
        return "replay" if (self.bitmap >> off) & 1 else "ok"

    def update(self, seq: int) -> int:
        """Record ``seq`` (already checked); returns the change in missing numbers
        (the numbers it skipped ahead, or -1 when it fills an earlier gap)."""
        if seq > self.top:
            gap = seq - self.top - 1 if self.top >= 0 else 0
            shift = seq - self.top
            self.bitmap = ((self.bitmap << shift) | 1) & ((1 << self.size) - 1)
            self.top = seq
            return gap
        self.bitmap |= 1 << (self.top - seq)
        return -1

    def check_and_update(self, seq: int) -> str:
        v = self.check(seq)
        if v == "ok":
            self.update(seq)
        return v


@dataclass
class Stats:
    """Counters of a receiving endpoint, written as JSON by the runtime's ``--stats``."""

    received: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    applied: dict[str, int] = field(
        default_factory=lambda: {"actual": 0, "predicted": 0, "fallback": 0}
    )
    gaps: int = 0
    sessions: int = 0

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def as_dict(self) -> dict[str, object]:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "rejected": dict(sorted(self.rejected.items())),
            "applied": dict(self.applied),
            "gaps": self.gaps,
            "sessions": self.sessions,
        }


@dataclass
class _Peer:
    session: int
    window: ReplayWindow = field(default_factory=ReplayWindow)


class BlackChannel:
    """Receiving side of one endpoint: decode, authenticate, address, order.

    Parameters
    ----------
    key : bytes or None
        32-byte key; ``None`` accepts only insecure packets (``--insecure``).
    expect_direction : int
        :data:`~dualrate.runtime.protocol.MEASUREMENT` at the remote,
        :data:`~dualrate.runtime.protocol.CONTROL` at the local (which also takes the
        remote's :data:`~dualrate.runtime.protocol.REFUSAL`).
    plant_id : int or None
        The only plant id accepted (the local side), or ``None`` for any (the remote).
    steps_per_period : int or None
        ``L N``: a measurement's applied pieces must start before it (``n < L N``), else
        it is refused as ``applied``; ``None`` checks only what the decoder checks.
    owner_live : callable or None
        ``owner_live(plant_id, session)``: whether the followed ``session`` of ``plant_id``
        is live; a newer session is then refused as ``owned``. ``None``: always follow.
    own_session : int or None
        The receiver's session (the local): a refusal for another session of its plant id
        is refused as ``other-session`` before it touches the window.
    """

    def __init__(
        self,
        key: bytes | None,
        expect_direction: int,
        plant_id: int | None = None,
        *,
        steps_per_period: int | None = None,
        owner_live: Callable[[int, int], bool] | None = None,
        own_session: int | None = None,
    ) -> None:
        if key is not None and len(key) != P.KEY_SIZE:
            raise ValueError("key: must be 32 bytes")
        if steps_per_period is not None and steps_per_period < 1:
            raise ValueError("steps_per_period: must be positive")
        self.key = key
        self.expect_direction = expect_direction
        self.plant_id = plant_id
        self.steps_per_period = steps_per_period
        self.owner_live = owner_live
        self.own_session = own_session
        self._directions = (
            (P.CONTROL, P.REFUSAL) if expect_direction == P.CONTROL else (expect_direction,)
        )
        self.stats = Stats()
        self._peers: dict[int, _Peer] = {}

    def _refuse(self, reason: str, d: P.Datagram | None = None) -> Rejected:
        self.stats.reject(reason)
        return Rejected(reason, d)

    def accept(self, data: bytes) -> P.Datagram:
        """The datagram if every check passes; else :class:`Rejected` (counted)."""
        self.stats.received += 1
        try:
            d = P.decode(data, self.key)
        except P.ProtocolError as exc:
            raise self._refuse(exc.reason) from None
        if d.direction not in self._directions:
            raise self._refuse("direction")
        if self.plant_id is not None and d.plant_id != self.plant_id:
            raise self._refuse("plant")
        LN = self.steps_per_period
        if LN is not None and d.applied and d.applied[-1][0] >= LN:
            raise self._refuse("applied")
        r = d.refusal
        if r is not None and self.own_session is not None and r.session != self.own_session:
            raise self._refuse("other-session")
        peer = self._peers.get(d.plant_id)
        if peer is None:
            peer = self._peers[d.plant_id] = _Peer(d.session)
            self.stats.sessions += 1
        elif d.session < peer.session:
            raise self._refuse("old-session", d)
        elif d.session > peer.session:
            if self.owner_live is not None and self.owner_live(d.plant_id, peer.session):
                raise self._refuse("owned", d)
            peer.session, peer.window = d.session, ReplayWindow()
            self.stats.sessions += 1
        verdict = peer.window.check(d.seq)
        if verdict != "ok":
            raise self._refuse(verdict)
        self.stats.gaps += peer.window.update(d.seq)
        self.stats.accepted += 1
        return d

    def revoke(self, reason: str) -> None:
        """Refuse, under ``reason``, the packet just accepted: a check only the node can make
        (``late``: a control packet older than its use; ``early``). Its sequence number stays
        recorded, so a copy of it is still a ``replay``."""
        self.stats.accepted -= 1
        self.stats.reject(reason)

    def session_of(self, plant_id: int) -> int | None:
        """The sender session currently followed for ``plant_id``."""
        peer = self._peers.get(plant_id)
        return None if peer is None else peer.session
