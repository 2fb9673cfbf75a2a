"""The remote's answers to the measurements it does not obey (sans-I/O).

A remote that serves a local it disagrees with, or a second local on a running plant, would
run a loop nobody designed; one that silently drops a wrong key's datagrams leaves the local
blaming the address. :class:`Refusals` answers each such measurement with a
:data:`~dualrate.runtime.protocol.REFUSAL` datagram the local can read, and logs one line per
cause:

========================  ====================================================================
cause                     answer
========================  ====================================================================
fingerprint differs       ``REFUSE_MISMATCH``, authenticated, with the remote's fingerprint
                          fields: the local names the field that differs and stops
plant id owned            ``REFUSE_OWNED``, authenticated: another session of the plant id
                          is live (``owned``), or newer (``old-session``)
authentication failed     ``REFUSE_AUTH``, **not** authenticated (the sender does not hold
                          the key), with the count of failed datagrams from that address and
                          the digest of the datagram received; only to an address that never
                          sent a valid datagram, at most :data:`AUTH_NOTICES` times, and never
                          larger than the datagram it answers (no amplification). A local
                          stops on it only if the digest is one of its own measurements (the
                          datagram arrived intact: the keys differ, it was not corrupted) and
                          it never got a valid control packet, so a forged one cannot stop a
                          running loop.
========================  ====================================================================

Every answer carries the refused local's session, and each refused ``(plant id, session)``
has its own sequence numbers (continued by its control packets should it be obeyed later) and
gets at most :data:`ANSWERS` answers (a local stops at the first; replays of an old session's
datagrams are answered no more). The tables are bounded (:data:`MAX_TRACKED`) and forgotten
after ``EXPIRE_S`` of silence.

Examples
--------
>>> from dualrate.runtime import protocol as P
>>> from dualrate.runtime.blackchannel import Rejected
>>> from dualrate.runtime.fingerprint import Fingerprint
>>> fp = Fingerprint(P.VERSION, "di-p", "state", 2, 3, 2, 0.1, 0.001)
>>> lines = []
>>> r = Refusals(fp, session_id=9, key=None, log=lines.append)
>>> m = P.Datagram.measurement(plant_id=1, session=5, seq=0, k=0, sent_at=0.0, y=0.0,
...                            x=(0.0, 0.0), u_last=0.0)
>>> r.refuse(m, ("local", 1), P.REFUSE_MISMATCH, now=1.0)
>>> ((data, addr),) = r.take()
>>> d = P.decode(data, None)
>>> (d.direction, d.k, d.refusal.session, Fingerprint.decode(d.refusal.fields) == fp)
(3, 0, 5, True)
>>> lines[0][:60]
'dualrate remote: refuses plant 1 session 5 at local:1: its f'
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from hashlib import sha256
from typing import Any

from dualrate.runtime import protocol as P
from dualrate.runtime.blackchannel import Rejected
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.tags import TAG_SIZE

AUTH_REASONS = frozenset({"tag", "insecure", "secure"})
"""The decoder's refusals that mean the datagram failed authentication."""

AUTH_NOTICES = 8
"""Unauthenticated ``REFUSE_AUTH`` answers sent to one address at most."""

ANSWERS = 8
"""Refusals sent to one refused ``(plant id, session)`` at most."""

MAX_TRACKED = 1024
"""Refused sessions, and addresses that failed authentication, remembered at most."""

EXPIRE_S = 30.0
"""Seconds of silence after which a refused session or a failing address is forgotten."""

KEPT = 16
"""Digests of its last measurements a local keeps, to recognise a notice for one of them."""

_NOTICE_SIZE = P.HEADER_SIZE + 14 + 16 + TAG_SIZE  # a REFUSE_AUTH datagram


@dataclass
class _Refused:
    seq: int = 0
    sent: int = 0
    last: float = 0.0


@dataclass
class _Failing:
    failed: int = 0
    known: bool = False  # the address also sent valid datagrams (a corrupted one failed)
    notices: int = 0
    last: float = 0.0


class Refusals:
    """Builds and counts the remote's refusals; its datagrams go out with the control packets.

    Parameters
    ----------
    fingerprint : Fingerprint
        The remote's own.
    session_id : int
        The remote's session id.
    key : bytes or None
        The link key (refusals of a mismatch or an owned plant id are authenticated).
    log : callable or None
        Receives one line per refused session and per address that fails authentication.
    """

    def __init__(
        self,
        fingerprint: Fingerprint,
        *,
        session_id: int,
        key: bytes | None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.fingerprint = fingerprint
        self.digest = fingerprint.digest
        self._fields = fingerprint.encode()
        self.session_id = session_id
        self.key = key
        self._log = log
        self.counts: Counter[str] = Counter()
        self._refused: dict[tuple[int, int], _Refused] = {}
        self._failing: dict[Any, _Failing] = {}
        self._out: list[tuple[bytes, Any]] = []

    def refuse(self, d: P.Datagram, addr: Any, reason: int, now: float) -> None:
        """Answer the measurement ``d`` from ``addr`` with a refusal (``REFUSE_MISMATCH`` or
        ``REFUSE_OWNED``)."""
        key = (d.plant_id, d.session)
        st = self._refused.get(key)
        if st is None:
            if len(self._refused) >= MAX_TRACKED:
                self.counts["untracked"] += 1
                return
            st = self._refused[key] = _Refused()
            if self._log is not None:
                why = (
                    f"its fingerprint differs from this remote's ({_fields_text(self.fingerprint)})"
                    if reason == P.REFUSE_MISMATCH
                    else f"plant id {d.plant_id} is owned by another session"
                )
                self._log(
                    f"dualrate remote: refuses plant {d.plant_id} session {d.session} "
                    f"at {_addr(addr)}: {why}"
                )
        st.last = now
        self.counts["mismatch" if reason == P.REFUSE_MISMATCH else "owned"] += 1
        if st.sent >= ANSWERS:
            return
        fields = self._fields if reason == P.REFUSE_MISMATCH else b""
        refusal = P.Refusal(reason, d.session, 0, fields)
        self._send(d.plant_id, st.seq, d.k, now, refusal, addr, self.key)
        st.seq = (st.seq + 1) & 0xFFFFFFFF
        st.sent += 1

    def rejected(
        self, exc: Rejected, data: bytes, addr: Any, now: float, known: Callable[[Any], bool]
    ) -> None:
        """A datagram the black channel refused: answer an owned plant id, count and answer
        an authentication failure (``known(addr)``: whether a plant runs at ``addr``)."""
        if exc.reason in ("owned", "old-session") and exc.datagram is not None:
            self.refuse(exc.datagram, addr, P.REFUSE_OWNED, now)
            return
        if exc.reason not in AUTH_REASONS:
            return
        self.counts["auth_failed"] += 1
        st = self._failing.get(addr)
        if st is None:
            if len(self._failing) >= MAX_TRACKED:
                return
            st = self._failing[addr] = _Failing(known=known(addr))
            if not st.known and self._log is not None:
                self._log(
                    f"dualrate remote: authentication failed on datagrams from {_addr(addr)}: "
                    "wrong key?"
                )
        st.failed += 1
        st.last = now
        head = P.peek_header(data)
        if st.known or head is None or st.notices >= AUTH_NOTICES or len(data) < _NOTICE_SIZE:
            return
        plant_id, session, k = head
        refusal = P.Refusal(P.REFUSE_AUTH, session, st.failed, received_digest(data))
        self._send(plant_id, st.notices, k, now, refusal, addr, None)
        st.notices += 1

    def accepted_from(self, addr: Any) -> None:
        """A valid datagram came from ``addr``: its failures were corruption, not a key."""
        if self._failing:
            st = self._failing.get(addr)
            if st is not None:
                st.known = True

    def seq_of(self, plant_id: int, session: int) -> int:
        """The next sequence number for a session obeyed after it was refused (0 if never)."""
        st = self._refused.pop((plant_id, session), None)
        return 0 if st is None else st.seq

    def take(self) -> list[tuple[bytes, Any]]:
        """The refusals to send with their addresses; the queue is emptied."""
        out, self._out = self._out, []
        return out

    def sweep(self, now: float) -> None:
        """Forget what was silent for :data:`EXPIRE_S`."""
        for table in (self._refused, self._failing):
            for k in [k for k, st in table.items() if now - st.last > EXPIRE_S]:
                del table[k]

    @property
    def wrong_key(self) -> int:
        """Datagrams that failed authentication from addresses that never sent a valid one."""
        return sum(st.failed for st in self._failing.values() if not st.known)

    def stats(self) -> dict[str, Any]:
        """``refused`` (measurements answered by reason), ``authentication_failed`` (from
        addresses that never sent a valid datagram: a wrong key), ``fingerprint``."""
        c = self.counts
        return {
            "refused": {r: c[r] for r in ("mismatch", "owned")},
            "authentication_failed": self.wrong_key,
            "fingerprint": _fields_text(self.fingerprint),
        }

    def _send(
        self,
        plant_id: int,
        seq: int,
        k: int,
        now: float,
        refusal: P.Refusal,
        addr: Any,
        key: bytes | None,
    ) -> None:
        d = P.Datagram.refused(
            plant_id=plant_id, session=self.session_id, seq=seq, k=k, sent_at=now, refusal=refusal
        )
        self._out.append((P.encode(d, key), addr))
        self.counts["sent"] += 1


def _fields_text(fp: Fingerprint) -> str:
    return (
        f"strategy {fp.strategy}, sensing {fp.sensing}, order {fp.order}, H {fp.H}, "
        f"N {fp.N}, T {fp.T:g}, t {fp.t:g}"
    )


def _addr(addr: Any) -> str:
    if isinstance(addr, tuple) and len(addr) >= 2:
        return f"{addr[0]}:{addr[1]}"
    return str(addr)


# -- the local's side ------------------------------------------------------------------------


def refusal_reason(r: P.Refusal, local: Fingerprint, plant_id: int) -> str | None:
    """The line a local ends with on an authenticated refusal ``r``; ``None`` for a mismatch
    whose fields are the local's own (the remote got a fingerprint corrupted on an insecure
    link: nothing differs).

    >>> fp = Fingerprint(P.VERSION, "di-p", "state", 2, 3, 2, 0.1, 0.001)
    >>> theirs = Fingerprint(P.VERSION, "dd-p", "state", 2, 3, 2, 0.1, 0.001)
    >>> refusal_reason(P.Refusal(P.REFUSE_MISMATCH, 5, 0, theirs.encode()), fp, 1)
    'remote refuses: strategy: remote dd-p, local di-p'
    >>> refusal_reason(P.Refusal(P.REFUSE_OWNED, 5), fp, 1)
    'remote refuses: plant id 1 is owned by another session'
    >>> refusal_reason(P.Refusal(P.REFUSE_MISMATCH, 5, 0, fp.encode()), fp, 1) is None
    True
    """
    if r.reason == P.REFUSE_MISMATCH:
        try:
            theirs = Fingerprint.decode(r.fields)
        except ValueError:
            text = f"its fingerprint differs (fields {r.fields.hex() or 'none'})"
        else:
            why = local.differs(theirs)
            if why is None:
                return None
            text = why
    elif r.reason == P.REFUSE_OWNED:
        text = f"plant id {plant_id} is owned by another session"
    else:
        text = f"reason {r.reason}"
    return f"remote refuses: {text}"


class AuthWatch:
    """The local's reading of the remote's notices that it failed to authenticate our datagrams.

    A notice (:data:`~dualrate.runtime.protocol.REFUSE_AUTH`, sent without a tag) carries the
    digest of the datagram the remote received (:func:`received_digest`). The local keeps the
    digests of its last :data:`KEPT` measurements (:meth:`sent`): a notice for one of them says
    that the remote got the datagram intact and still could not authenticate it, so the keys
    differ. One whose digest is not ours answers a datagram corrupted on the way (or is
    forged) and is ignored. :meth:`notice` returns ``(k, reason)`` to stop on, else ``None``.

    >>> w = AuthWatch(session=5)
    >>> w.sent(b"measurement of period 0")
    >>> w.notice(0, 1, received_digest(b"corrupted on the way")) is None
    True
    >>> w.notice(0, 1, received_digest(b"measurement of period 0"))
    (0, 'remote refuses: authentication failed on 1 datagram: wrong key?')
    """

    def __init__(self, session: int) -> None:
        self.session = session
        self._sent: deque[bytes] = deque(maxlen=KEPT)
        self.ignored = 0

    def sent(self, data: bytes) -> None:
        """A measurement went out as ``data``."""
        self._sent.append(received_digest(data))

    def notice(self, k: int, count: int, digest: bytes) -> tuple[int, str] | None:
        """The remote's notice for the measurement of period ``k``, received as ``digest``;
        ``count`` datagrams from our address failed there."""
        if digest not in self._sent:
            self.ignored += 1
            return None
        n = f"{count} datagram" + ("" if count == 1 else "s")
        return k, f"remote refuses: authentication failed on {n}: wrong key?"

    def failure(self, data: bytes) -> tuple[int, str] | None:
        """A datagram that failed authentication here: the remote's notice (it has no tag)
        for this session, else ``None`` (a datagram made with another key, or corrupted)."""
        try:
            d = P.decode(data, None)
        except P.ProtocolError:
            return None
        r = d.refusal
        if r is None or r.reason != P.REFUSE_AUTH or r.session != self.session:
            return None
        return self.notice(d.k, r.count, r.fields)


def received_digest(data: bytes) -> bytes:
    """What a ``REFUSE_AUTH`` notice carries of the datagram it answers: its SHA-256, 16 bytes.

    >>> len(received_digest(b"x"))
    16
    """
    return sha256(data).digest()[:16]
