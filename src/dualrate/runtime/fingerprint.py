"""What the two sides of a loop must agree on, carried in every measurement as a digest.

A local and a remote built from different scenarios or strategies would accept each other's
packets and run a loop that neither was designed for. Each measurement therefore carries the
first 8 bytes of the SHA-256 of the local's :class:`Fingerprint`; a remote whose own differs
refuses the measurement and answers with its fields
(:data:`~dualrate.runtime.protocol.REFUSE_MISMATCH`), so that the local names the field that
differs (:meth:`Fingerprint.differs`).

================  ==========================================================================
field             meaning
================  ==========================================================================
``version``       the protocol version (:data:`~dualrate.runtime.protocol.VERSION`)
``strategy``      the strategy's name: the PD kind and whether packets carry estimates
``sensing``       what a measurement carries: ``state`` or ``output`` (``[sensor] measures``)
``order``         the model's order: the sensed state's length, the estimator's state
``H``             the packet horizon
``N``             the multiplicity
``T``             the fast period, s
``t``             the basic period, s (the applied pieces count in it)
================  ==========================================================================

The plant id's owner session is the measurement header's ``session`` (see
:mod:`dualrate.runtime.remote_session`).

Examples
--------
>>> import dataclasses
>>> from dualrate.scenarios import load_scenario
>>> from dualrate.strategies import get
>>> sc = load_scenario("experiment")
>>> local = Fingerprint.of(sc.system(), get("di-p"))
>>> remote = Fingerprint.of(sc.system(config=dataclasses.replace(sc.config, H=8)), get("di-p"))
>>> local.differs(remote)
'H: remote 8, local 3'
>>> Fingerprint.decode(local.encode()) == local, len(local.digest)
(True, 8)
"""

from __future__ import annotations

import struct
from dataclasses import astuple, dataclass, fields
from hashlib import sha256

from dualrate.runtime.protocol import FINGERPRINT_SIZE, VERSION
from dualrate.strategies import Strategy
from dualrate.system import System

_FIELDS = struct.Struct("!B8s8sIIIdd")


@dataclass(frozen=True)
class Fingerprint:
    """The fields a remote must share with the local it serves (see the module docstring)."""

    version: int
    strategy: str
    sensing: str
    order: int
    H: int
    N: int
    T: float
    t: float

    @classmethod
    def of(cls, system: System, strategy: Strategy) -> Fingerprint:
        """The fingerprint of a side running ``strategy`` on ``system``."""
        tm = system.config.timing
        return cls(
            VERSION,
            strategy.name,
            system.sensor.measures,
            system.model.order,
            system.config.horizon,
            tm.N,
            tm.T,
            tm.t,
        )

    def encode(self) -> bytes:
        """The fields in network byte order (what a refusal carries)."""
        return _FIELDS.pack(
            self.version,
            self.strategy.encode("ascii"),
            self.sensing.encode("ascii"),
            self.order,
            self.H,
            self.N,
            self.T,
            self.t,
        )

    @classmethod
    def decode(cls, data: bytes) -> Fingerprint:
        """The fields :meth:`encode` wrote; ``ValueError`` if ``data`` is not that."""
        if len(data) != _FIELDS.size:
            raise ValueError(f"fingerprint: {len(data)} bytes, need {_FIELDS.size}")
        v, strategy, sensing, order, H, N, T, t = _FIELDS.unpack(data)
        name = strategy.rstrip(b"\0").decode("ascii", "replace")
        return cls(v, name, sensing.rstrip(b"\0").decode("ascii", "replace"), order, H, N, T, t)

    @property
    def digest(self) -> bytes:
        """What a measurement carries: the first 8 bytes of the SHA-256 of :meth:`encode`."""
        return sha256(self.encode()).digest()[:FINGERPRINT_SIZE]

    def differs(self, remote: Fingerprint) -> str | None:
        """The first field in which ``remote`` differs from this (the local's) fingerprint,
        as ``"FIELD: remote A, local B"``; ``None`` when they agree."""
        for f, mine, theirs in zip(fields(self), astuple(self), astuple(remote), strict=True):
            if mine != theirs:
                return f"{f.name}: remote {_text(theirs)}, local {_text(mine)}"
        return None


def _text(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)
