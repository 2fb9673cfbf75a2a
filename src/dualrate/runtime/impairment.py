"""Sans-I/O network impairment for the relay: one :class:`Impairer` per link direction.

An :class:`Impairment` describes what one direction of one link does to datagrams, with
netem's names where they fit: a one-way ``delay`` law, a ``loss`` model, and the percentages
``duplicate``, ``reorder`` (with ``reorder_gap``) and ``corrupt``. An :class:`Impairer` applies
it: given a datagram and the current time ``now`` it returns the :class:`Decision` list (when
to send which bytes, and why). It never reads a clock, sleeps or touches a socket; the relay
(:mod:`dualrate.runtime.relay`) does the I/O.

The order of the decisions for one datagram:

1. ``loss``: a lost datagram gives one decision with action ``lost`` and nothing to send.
2. The original: a delay drawn from ``delay`` (0 if ``None``); with probability ``reorder`` %
   it is held back a further ``reorder_gap`` s (action ``reordered``, else ``delayed``, or
   ``passed`` when the direction has no delay law and nothing happened); with probability
   ``corrupt`` % one uniformly chosen bit is flipped (``+corrupted``).
3. With probability ``duplicate`` % a copy follows (``+duplicated``), with its own delay,
   reorder and corruption draws.

Each decision kind has its own random stream, so switching duplication, reordering or
corruption on or off leaves the loss pattern and the originals' delays unchanged. The loss
stream of direction lr (rl) is the one :meth:`NetworkModel.realise
<dualrate.network.model.NetworkModel.realise>` uses for ``lr_lost`` (``rl_lost``) with the same
seed: when each direction carries exactly one datagram per sensor period, the k-th datagram is
lost exactly where the simulator's realisation loses period k.

>>> from dualrate.network.delay import Constant
>>> from dualrate.network.loss import Bernoulli
>>> imp = Impairer(Impairment(delay=Constant(0.02), loss=Bernoulli(0.0)), "lr", seed=1)
>>> [(d.action, d.send_time, d.data) for d in imp.process(b"abc", now=10.0)]
[('delayed', 10.02, b'abc')]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualrate.network.delay import Constant
from dualrate.network.delay.base import DelayLaw
from dualrate.network.delay.scaled import Scaled
from dualrate.network.loss import Bernoulli, GilbertElliott
from dualrate.network.loss.base import LossModel

DIRECTIONS = ("lr", "rl")
"""Link directions: local -> remote (measurements) and remote -> local (control packets)."""

_BLOCK = 64  # delays are drawn this many at a time (the sequence does not depend on it)


@dataclass(frozen=True)
class Impairment:
    """What one direction of a link does to datagrams (netem's names where they fit).

    Attributes
    ----------
    delay : DelayLaw or None
        One-way delay law, s (scenario time); ``None``: no delay.
    loss : LossModel or None
        Loss model with a per-packet stream (``Bernoulli``, ``GilbertElliott``); ``None``: none.
    duplicate : float
        Percentage of delivered datagrams that are sent twice.
    reorder : float
        Percentage of sent datagrams held back by ``reorder_gap`` so that later ones overtake
        them. netem's ``gap`` counts packets; here it is a time, because a periodic stream
        with one packet per sensor period has nothing in flight to overtake otherwise.
    reorder_gap : float
        Extra hold of a reordered datagram, s (scenario time).
    corrupt : float
        Percentage of sent datagrams with one random bit flipped.
    """

    delay: DelayLaw | None = None
    loss: LossModel | None = None
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_gap: float = 0.0
    corrupt: float = 0.0

    def __post_init__(self) -> None:
        for name in ("duplicate", "reorder", "corrupt"):
            v = getattr(self, name)
            if not 0 <= v <= 100:
                raise ValueError(f"{name}: must be a percentage in [0, 100]")
        if not (self.reorder_gap >= 0 and math.isfinite(self.reorder_gap)):
            raise ValueError("reorder_gap: must be a non-negative number of seconds")
        if self.reorder > 0 and self.reorder_gap == 0:
            raise ValueError("reorder_gap: must be positive when reorder > 0")
        if self.loss is not None:
            try:
                self.loss.stream()
            except NotImplementedError:
                raise ValueError(
                    f"loss: {type(self.loss).__name__} has no per-packet form"
                ) from None

    @classmethod
    def none(cls) -> Impairment:
        """No impairment: every datagram passes at once (the nominal run).

        >>> Impairment.none().is_none
        True
        """
        return cls()

    @property
    def is_none(self) -> bool:
        """Whether this direction leaves datagrams untouched."""
        return (
            self.delay is None
            and self.loss is None
            and self.duplicate == 0
            and self.reorder == 0
            and self.corrupt == 0
        )


@dataclass(frozen=True)
class Decision:
    """One decision of an :class:`Impairer` about one emission of a datagram.

    Attributes
    ----------
    time : float
        Relay clock when the datagram arrived, s.
    direction : str
        ``"lr"`` or ``"rl"``.
    seq : int
        Index of the datagram in this direction of this impairer, from 0.
    size : int
        Datagram size, bytes.
    action : str
        ``lost``, or ``delayed`` / ``reordered`` / ``passed``, followed by ``+duplicated`` for
        the copy and ``+corrupted`` when a bit was flipped.
    delay_ms : float or None
        Hold before sending, ms of scenario time (the drawn delay plus any reorder gap);
        ``None`` when lost. The wall-clock hold is ``delay_ms * time_scale``.
    send_time : float or None
        Relay clock at which to send, s; ``None`` when lost.
    copy : int
        0 for the original, 1 for the duplicate.
    bit : int or None
        Index of the flipped bit (``byte * 8 + bit``, bit 0 the least significant).
    data : bytes
        What to send (empty when lost).
    """

    time: float
    direction: str
    seq: int
    size: int
    action: str
    delay_ms: float | None
    send_time: float | None
    copy: int = 0
    bit: int | None = None
    data: bytes = field(default=b"", repr=False)

    @property
    def lost(self) -> bool:
        return self.send_time is None

    def record(self) -> dict[str, Any]:
        """The decision as a flat dict for the log (without the bytes)."""
        return {
            "time": round(self.time, 6),
            "direction": self.direction,
            "seq": self.seq,
            "size": self.size,
            "action": self.action,
            "delay_ms": None if self.delay_ms is None else round(self.delay_ms, 4),
            "send_time": None if self.send_time is None else round(self.send_time, 6),
            "copy": self.copy,
            "bit": self.bit,
        }


class _Delays:
    """Block-buffered draws from a delay law (the same sequence as one-by-one draws)."""

    def __init__(self, law: DelayLaw, rng: np.random.Generator) -> None:
        self.law, self.rng = law, rng
        self.buf: list[float] = []

    def next(self) -> float:
        if not self.buf:
            self.buf = self.law.sample(self.rng, _BLOCK).tolist()[::-1]
        return self.buf.pop()


class Impairer:
    """Applies one direction's :class:`Impairment`, datagram by datagram.

    Parameters
    ----------
    impairment : Impairment
        What to do.
    direction : str
        ``"lr"`` or ``"rl"``; chooses the random streams (see the module docstring).
    seed : int
        Seed of all the streams, as in ``Scenario.realise(seed)``.
    time_scale : float
        Wall-clock seconds per scenario second: ``send_time = now + delay * time_scale``.

    >>> from dualrate.network.loss import Bernoulli
    >>> imp = Impairer(Impairment(loss=Bernoulli(0.999, 1)), "rl", seed=3)
    >>> [d.action for k in range(4) for d in imp.process(b"x", float(k))]
    ['lost', 'passed', 'lost', 'passed']
    """

    def __init__(
        self, impairment: Impairment, direction: str, seed: int, *, time_scale: float = 1.0
    ) -> None:
        if direction not in DIRECTIONS:
            raise ValueError(f"direction: must be one of {', '.join(DIRECTIONS)}")
        if not (time_scale > 0 and math.isfinite(time_scale)):
            raise ValueError("time_scale: must be positive")
        self.impairment, self.direction, self.time_scale = impairment, direction, time_scale
        d = DIRECTIONS.index(direction)
        s_lr, s_rl, s_tau = np.random.SeedSequence(seed).spawn(3)
        s_delay, s_dup, s_reorder, s_corrupt = s_tau.spawn(2)[d].spawn(4)
        self._loss_rng = np.random.default_rng(s_lr if d == 0 else s_rl)
        self._loss = impairment.loss.stream() if impairment.loss is not None else None
        self._dup_rng = np.random.default_rng(s_dup)
        self._reorder_rng = np.random.default_rng(s_reorder)
        self._corrupt_rng = np.random.default_rng(s_corrupt)
        law = impairment.delay if impairment.delay is not None else Constant(0.0)
        self._delays = _Delays(law, np.random.default_rng(s_delay))
        self._law = law
        self.seq = 0

    def process(self, data: bytes, now: float) -> list[Decision]:
        """The decisions for a datagram that arrived at ``now`` (relay clock, s)."""
        seq, self.seq = self.seq, self.seq + 1
        imp = self.impairment
        if self._loss is not None and self._loss.lost(self._loss_rng):
            return [Decision(now, self.direction, seq, len(data), "lost", None, None)]
        out = [
            self._emit(data, now, seq, 0, self._delays.next(), self._reorder_rng, self._corrupt_rng)
        ]
        if imp.duplicate > 0 and self._dup_rng.random() < imp.duplicate / 100:
            rng = self._dup_rng  # every draw of the copy comes from the duplicate stream
            delay = float(self._law.sample(rng, 1)[0])
            out.append(self._emit(data, now, seq, 1, delay, rng, rng))
        return out

    def _emit(
        self,
        data: bytes,
        now: float,
        seq: int,
        copy: int,
        delay: float,
        reorder_rng: np.random.Generator,
        corrupt_rng: np.random.Generator,
    ) -> Decision:
        imp = self.impairment
        tags = ["passed" if imp.delay is None else "delayed"]
        if imp.reorder > 0 and reorder_rng.random() < imp.reorder / 100:
            delay += imp.reorder_gap
            tags[0] = "reordered"
        if copy:
            tags.append("duplicated")
        bit = None
        if imp.corrupt > 0 and corrupt_rng.random() < imp.corrupt / 100 and data:
            bit = int(corrupt_rng.integers(len(data) * 8))
            data = flip_bit(data, bit)
            tags.append("corrupted")
        send = now + delay * self.time_scale
        return Decision(
            now, self.direction, seq, len(data), "+".join(tags), delay * 1e3, send, copy, bit, data
        )


def flip_bit(data: bytes, bit: int) -> bytes:
    """``data`` with bit ``bit`` (``byte * 8 + bit``, bit 0 least significant) inverted.

    >>> flip_bit(b"\\x00\\x01", 8)
    b'\\x00\\x00'
    """
    b = bytearray(data)
    b[bit // 8] ^= 1 << (bit % 8)
    return bytes(b)


def link_impairments(
    scenario: Any,
    *,
    split: float = 0.5,
    loss_model: str = "scenario",
    ge: tuple[float, float, float, float] | None = None,
    duplicate: float = 0.0,
    reorder: float = 0.0,
    reorder_gap: float | None = None,
    corrupt: float = 0.0,
) -> dict[str, Impairment]:
    """The two directions' impairments for a :class:`~dualrate.scenarios.Scenario`.

    Parameters
    ----------
    scenario : Scenario
        Supplies the round-trip delay law, the per-link Bernoulli ``p`` and the cap ``M``.
    split : float
        Share of the round trip given to the lr link: lr draws ``split * tau``, rl draws
        ``(1 - split) * tau``, each from an independent draw ``tau`` of the round-trip law.
        0.5 halves the law's shift, scale and maximum on each link.
    loss_model : str
        ``"scenario"`` (each link's loss model of the scenario, Bernoulli or
        Gilbert-Elliott), ``"bernoulli"`` (the same, refused unless both are Bernoulli) or
        ``"gilbert-elliott"`` (the channel of ``ge`` on both links).
    ge : tuple of float
        ``(p, r, h, k)`` of the Gilbert-Elliott channel on both links (required for it); the
        cap is each link's ``max_consecutive`` from the scenario.
    duplicate, reorder, corrupt : float
        Percentages, the same on both links.
    reorder_gap : float or None
        Hold of a reordered datagram, s; default: ``NT`` plus the link's largest delay, so a
        held datagram arrives after the next sensor period's datagram.

    >>> from dualrate.scenarios import load_scenario
    >>> imps = link_impairments(load_scenario("paper"))
    >>> imps["lr"].delay.upper, imps["rl"].loss
    (0.04, Bernoulli(p=0.3, max_consecutive=3))
    """
    if not 0 <= split <= 1:
        raise ValueError("split: must be in [0, 1]")
    net = scenario.network
    nt = scenario.config.timing.NT
    out: dict[str, Impairment] = {}
    for d, base, share in (("lr", net.lr, split), ("rl", net.rl, 1 - split)):
        delay = Scaled(net.delay, share)
        loss: LossModel
        if loss_model == "scenario":
            loss = base
        elif loss_model == "bernoulli":
            if not isinstance(base, Bernoulli):
                raise ValueError(f"loss_model: the scenario's {d} losses are not Bernoulli")
            loss = base
        elif loss_model == "gilbert-elliott":
            if ge is None:
                raise ValueError("ge: the Gilbert-Elliott model needs p, r, h, k")
            loss = GilbertElliott(*ge, max_consecutive=getattr(base, "max_consecutive", None))
        else:
            raise ValueError("loss_model: must be 'scenario', 'bernoulli' or 'gilbert-elliott'")
        gap = reorder_gap
        if gap is None:
            gap = nt + (delay.upper if math.isfinite(delay.upper) else 0.0)
        out[d] = Impairment(delay, loss, duplicate, reorder, gap if reorder > 0 else 0.0, corrupt)
    return out
