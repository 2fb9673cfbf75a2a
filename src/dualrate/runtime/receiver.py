"""The one receive path of the runtime: decode, check, and count what is refused.

Both nodes pass every datagram they read through a :class:`Receiver`. It decodes it with
:func:`~dualrate.runtime.protocol.decode`, checks the kind (and, on the local side, the
plant id), and counts refusals by :attr:`ProtocolError.reason` (plus ``unexpected`` for a
valid packet of the wrong kind or plant). Later checks (anti-replay, session pinning)
belong here too.

>>> from dualrate.runtime.protocol import CONTROL, Datagram, encode
>>> rx = Receiver(key=None, kind=CONTROL, plant_id=3)
>>> pkt = Datagram.control(plant_id=3, session=1, seq=0, k=0, sent_at=0.0, u_pi=(0.1,),
...                        measured=True)
>>> rx.accept(encode(pkt, None)).k
0
>>> rx.accept(b"junk") is None, dict(rx.rejected)
(True, {'size': 1})
"""

from __future__ import annotations

from collections import Counter

from dualrate.runtime.protocol import Datagram, ProtocolError, decode


class Receiver:
    """Decode datagrams of one kind; count the accepted and the refused ones.

    Parameters
    ----------
    key : bytes or None
        Link key (``None``: insecure link).
    kind : int
        The packet kind this node expects (``MEASUREMENT`` at the remote, ``CONTROL`` at the local).
    plant_id : int or None
        Accept only this plant (the local side); ``None`` accepts any (the remote).
    """

    def __init__(self, key: bytes | None, kind: int, plant_id: int | None = None) -> None:
        self.key = key
        self.kind = kind
        self.plant_id = plant_id
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def accept(self, data: bytes) -> Datagram | None:
        """The decoded packet, or ``None`` (counted in :attr:`rejected`) if refused."""
        try:
            d = decode(data, self.key)
        except ProtocolError as exc:
            self.rejected[exc.reason] += 1
            return None
        if d.kind != self.kind or (self.plant_id is not None and d.plant_id != self.plant_id):
            self.rejected["unexpected"] += 1
            return None
        self.accepted += 1
        return d

    def stats(self) -> dict[str, object]:
        """``{"accepted": n, "rejected": {reason: n}}``."""
        return {"accepted": self.accepted, "rejected": dict(sorted(self.rejected.items()))}
