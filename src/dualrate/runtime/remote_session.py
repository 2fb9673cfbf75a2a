"""The remote side as a sans-I/O session: many plants, each keyed by plant id and session.

:class:`RemoteSession` answers each measurement at once, to the address it came from, with
the control packet of that plant's :class:`~dualrate.nodes.RemoteController` (slow PI +
prediction stage + packet generator). When a plant's measurement of period k has not
arrived within the waiting time ``tau^lr_max`` after its expected arrival, the session's
timer fires (:meth:`~RemoteSession.handle_timer`) and that plant gets the packet built from
its estimates (``on_timeout``). It takes ``(datagram, addr, now)`` and hands back the
datagrams to send with their addresses (:meth:`~RemoteSession.datagrams_to_send`) and its
next deadline (:meth:`~RemoteSession.get_timer`); it never reads a clock, sleeps or touches
a socket. The socket adapter is :class:`~dualrate.runtime.remote.RemoteServer`.

Expected arrival: the remote does not share the local's clock; it learns each plant's
period grid from the arrivals themselves, ``base = min_m (a_m - m NT)`` over the last 16
measurements (the earliest arrival is the one with the least lr delay), so that the
measurement of period k is expected at ``base + k NT`` and declared lost at
``base + k NT + tau^lr_max`` (in the session's time, wall seconds: NT and the waiting time
are scaled by ``time_scale``).

Every datagram passes the black channel first
(:class:`~dualrate.runtime.blackchannel.BlackChannel`: tag, direction, session, anti-replay
window, the applied pieces' ``n`` below ``L N``); a measurement after its waiting time is
refused as ``late``, and one that does not carry what this remote's controller needs (the
sensed state of the model's order, or with output sensing the applied pieces) as
``sensing``. A measurement whose fingerprint differs from the remote's
(:mod:`~dualrate.runtime.fingerprint`) is refused as ``mismatch``, and a new session on a
plant id whose owner is *live* (a measurement obeyed within :data:`LIVE_PERIODS` NT, and
at least :data:`LIVE_MIN_S`) as
``owned``; both are answered with a refusal the local reads (:mod:`~dualrate.runtime.refusals`).
A plant's new session after that (its local restarted) replaces the old session's
controller. Each plant's controller is built by :meth:`RemoteController.for_system
<dualrate.nodes.RemoteController.for_system>`, so with output sensing it runs its own state
estimator; the prediction stage's matrices are shared.

Examples
--------
>>> from dualrate.runtime import protocol as P
>>> from dualrate.scenarios import load_scenario
>>> from dualrate.strategies import get
>>> sc = load_scenario("paper")
>>> remote = RemoteSession(sc.system(), get("di-p"), None, wait_lr=0.08, session_id=7)
>>> m = P.Datagram.measurement(plant_id=1, session=5, seq=0, k=0, sent_at=0.0, y=0.0,
...                            x=(0.0, 0.0), u_last=0.0, fingerprint=remote.refusals.digest)
>>> remote.receive_datagram(P.encode(m, None), ("local", 1), now=10.0)
>>> [(P.decode(d, None).k, addr) for d, addr in remote.datagrams_to_send(10.0)]
[(0, ('local', 1))]
>>> remote.get_timer()  # period 1's measurement is declared lost at 10 + NT + 0.08
10.28
"""

from __future__ import annotations

import heapq
import math
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from dualrate.config import ControllerConfig
from dualrate.messages import ControlPacket, Measurement
from dualrate.nodes import RemoteController
from dualrate.prediction import Predictor
from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.protocol import MEASUREMENT, REFUSE_MISMATCH, Datagram, encode
from dualrate.runtime.refusals import Refusals
from dualrate.strategies import Strategy
from dualrate.system import System

CATCH_UP_MAX = 50
"""A measurement more than this many periods ahead of the plant's state restarts it."""

LIVE_PERIODS = 5
"""A plant id is live while its session's last obeyed measurement is less than this many NT
(and :data:`LIVE_MIN_S`) old: another session of it is refused (``owned``); after that, a new
session (a restart) takes the plant over."""

LIVE_MIN_S = 1.0
"""Session seconds a plant id stays live at least (a short NT, or a small time scale, must not
let a stall of its local hand the plant to another)."""

SILENT_PERIODS = 25
"""Consecutive periods without a measurement after which no more estimated packets are sent."""

EXPIRE_S = 30.0
"""Seconds of silence after which a plant's session is forgotten."""

SWEEP_S = 1.0
"""Seconds between two looks for silent plants."""

PlantKey = tuple[int, int]
"""``(plant_id, session)`` of one local."""


@dataclass
class PlantState:
    """One plant's controller and counters at the remote."""

    ctrl: RemoteController
    addr: Any
    next_k: int
    offsets: deque[float] = field(default_factory=lambda: deque(maxlen=16))
    seq: int = 0
    silent: int = 0
    last_seen: float = 0.0
    recv_lr: int = 0
    sent_rl: int = 0
    timeouts: int = 0
    stale: int = 0

    @property
    def base(self) -> float:
        """The period grid's origin learnt from the arrivals (earliest ``a_m - m NT``)."""
        return min(self.offsets)


def default_wait_lr(config: ControllerConfig, delay_upper: float) -> float:
    """``tau^lr_max``: the delay law's upper bound, capped at ``NT / 2`` (scenario s).

    A measurement is declared lost only when it is later than any the delay law allows;
    the estimated packet then still reaches the local side within the period.

    >>> from dualrate.config import ControllerConfig, Timing
    >>> cfg = ControllerConfig(Timing(T=0.1, N=2, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=3)
    >>> default_wait_lr(cfg, 0.08), default_wait_lr(cfg, float("inf"))
    (0.08, 0.1)
    """
    half = config.timing.NT / 2
    return delay_upper if math.isfinite(delay_upper) and delay_upper < half else half


class RemoteSession:
    """Slow PI + prediction + packet generator for many plants, on datagrams (sans-I/O).

    Parameters
    ----------
    system : System
        Controller, the prediction stage's model, the reference ``r(t)`` (scenario time),
        the sensor and the estimator, the same for every plant.
    strategy : Strategy
        PD kind and whether the prediction stage runs.
    key : bytes or None
        Link key (``None``: insecure).
    wait_lr : float
        ``tau^lr_max``, scenario seconds.
    session_id : int
        This process's session id (:func:`~dualrate.runtime.blackchannel.new_session`).
    time_scale : float
        Seconds of the session's time (``now``) per scenario second.
    log : callable or None
        Receives one line per refused session and per address failing authentication.

    Attributes
    ----------
    plants : dict
        :class:`PlantState` by ``(plant_id, session)``.
    counts : Counter
        Totals: ``recv_lr``, ``sent_rl``, ``stale_lr``, ``timeouts``, ``sessions``,
        ``replaced``, ``expired``, ``applied_actual``, ``applied_predicted``,
        ``applied_fallback``.
    """

    def __init__(
        self,
        system: System,
        strategy: Strategy,
        key: bytes | None,
        *,
        wait_lr: float,
        session_id: int,
        time_scale: float = 1.0,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if not time_scale > 0:
            raise ValueError("time_scale: must be positive")
        config = system.config
        self.system = system
        self.config = config
        self.strategy = strategy
        self.key = key
        self.session_id = session_id
        LN = config.timing.steps_per_period
        self.channel = BlackChannel(
            key, MEASUREMENT, steps_per_period=LN, owner_live=self._owner_live
        )
        self.refusals = Refusals(
            Fingerprint.of(system, strategy), session_id=session_id, key=key, log=log
        )
        self._now = 0.0
        self.period = config.timing.NT * time_scale
        self.wait = wait_lr * time_scale
        self.plants: dict[PlantKey, PlantState] = {}
        self.counts: Counter[str] = Counter()
        self._heap: list[tuple[float, int, PlantKey, int]] = []
        self._n = 0
        self._outbox: list[tuple[Datagram, Any]] = []
        self._next_sweep: float | None = None
        self._predictor = (
            Predictor(config, system.model, strategy.kind) if strategy.prediction else None
        )
        self._estimates = system.new_estimator(strategy.prediction) is not None

    # -- time ------------------------------------------------------------------------------
    def get_timer(self) -> float | None:
        """The next waiting time to expire (session time), or ``None`` when none runs."""
        return self._heap[0][0] if self._heap else None

    def handle_timer(self, now: float) -> None:
        """The earliest waiting time expired (:meth:`get_timer` ``<= now``): send its plant
        the estimated packet. One expiry per call, so that the adapter can go back to its
        socket between them."""
        self._sweep(now)
        if not self._heap or self._heap[0][0] > now:
            return
        _, _, key, k = heapq.heappop(self._heap)
        st = self.plants.get(key)
        if st is None or st.next_k != k:
            return
        st.timeouts += 1
        self.counts["timeouts"] += 1
        pkt = st.ctrl.on_timeout(k)
        if pkt is not None:
            self._queue(st, pkt, key)
            self.counts["applied_predicted"] += 1
        else:
            self.counts["applied_fallback"] += 1
        st.next_k = k + 1
        st.silent += 1
        if st.silent < SILENT_PERIODS:
            self._schedule(st, key, k + 1)

    # -- datagrams -------------------------------------------------------------------------
    def receive_datagram(self, data: bytes, addr: Any, now: float) -> None:
        """A datagram arrived from ``addr`` at ``now`` (session time)."""
        self._now = now
        self._sweep(now)
        try:
            d = self.channel.accept(data)
        except Rejected as exc:
            self.refusals.rejected(exc, data, addr, now, self._known_addr)
            return
        if d.fingerprint != self.refusals.digest:
            self.channel.revoke("mismatch")
            if (d.plant_id, d.session) not in self.plants:  # else corrupted (no key): drop
                self.refusals.refuse(d, addr, REFUSE_MISMATCH, now)
            return
        self.refusals.accepted_from(addr)
        if not self._fits(d):
            self.channel.revoke("sensing")
            return
        key = (d.plant_id, d.session)
        st = self.plants.get(key)
        if st is None:
            # A new session of this plant (the local restarted): the black channel now
            # refuses the old one, so its controller is dropped too.
            for old in [x for x in self.plants if x[0] == d.plant_id]:
                del self.plants[old]
                self.counts["replaced"] += 1
        if st is None or d.k - st.next_k > CATCH_UP_MAX:
            st = PlantState(self._controller(d.plant_id, d.k), addr, d.k)
            st.seq = self.refusals.seq_of(*key)
            self.plants[key] = st
            self.counts["sessions"] += 1
        st.addr, st.last_seen = addr, now
        st.recv_lr += 1
        self.counts["recv_lr"] += 1
        if d.k < st.next_k:
            # After its waiting time (unacceptable delay): the estimated packet went instead.
            st.stale += 1
            self.counts["stale_lr"] += 1
            self.channel.revoke("late")
            return
        for kk in range(st.next_k, d.k):  # periods whose timeout has not fired yet
            st.ctrl.on_timeout(kk)
        pkt = st.ctrl.on_measurement(
            Measurement(
                k=d.k, y=d.y, x=d.x, u_last=d.u_last, plant_id=d.plant_id, applied=d.applied
            )
        )
        self._queue(st, pkt, key)
        self.counts["applied_actual"] += 1
        st.next_k, st.silent = d.k + 1, 0
        st.offsets.append(now - d.k * self.period)
        self._schedule(st, key, d.k + 1)

    def datagrams_to_send(self, now: float) -> list[tuple[bytes, Any]]:
        """The queued control packets with their addresses, encoded with ``sent_at = now``;
        the queue is emptied."""
        out = [(encode(replace(d, sent_at=now), self.key), addr) for d, addr in self._outbox]
        self._outbox.clear()
        return out + self.refusals.take()

    # -- internals -------------------------------------------------------------------------
    def _owner_live(self, plant_id: int, session: int) -> bool:
        """Whether ``session`` of ``plant_id`` had a measurement obeyed within
        :data:`LIVE_PERIODS` NT (the black channel's ``owner_live``)."""
        st = self.plants.get((plant_id, session))
        live = max(LIVE_PERIODS * self.period, LIVE_MIN_S)
        return st is not None and self._now - st.last_seen < live

    def _known_addr(self, addr: Any) -> bool:
        return any(st.addr == addr for st in self.plants.values())

    def _fits(self, d: Datagram) -> bool:
        """Whether a measurement carries what the controllers need: the applied pieces for
        the estimator (output sensing), else the state of the model's order for the
        prediction stage; the PI alone needs the output only."""
        if self._estimates:
            return bool(d.applied)
        return self._predictor is None or len(d.x) == self.system.model.order

    def _controller(self, plant_id: int, k_first: int) -> RemoteController:
        c = RemoteController.for_system(
            self.system, self.strategy, plant_id=plant_id, predictor=self._predictor
        )
        c.start_at_rest(k_first)  # the loop is at rest before its first period
        return c

    def _queue(self, st: PlantState, pkt: ControlPacket, key: PlantKey) -> None:
        d = Datagram.control(
            plant_id=key[0],
            session=self.session_id,
            seq=st.seq,
            k=pkt.k,
            sent_at=0.0,
            u_pi=pkt.u_pi,
            measured=pkt.measured,
        )
        st.seq = (st.seq + 1) & 0xFFFFFFFF
        st.sent_rl += 1
        self.counts["sent_rl"] += 1
        self._outbox.append((d, st.addr))

    def _schedule(self, st: PlantState, key: PlantKey, k: int) -> None:
        self._n += 1
        heapq.heappush(self._heap, (st.base + k * self.period + self.wait, self._n, key, k))

    def _sweep(self, now: float) -> None:
        """Forget the plants silent for :data:`EXPIRE_S` (looked for every :data:`SWEEP_S`)."""
        if self._next_sweep is None:
            self._next_sweep = now + SWEEP_S
        if now < self._next_sweep:
            return
        for key in [k for k, st in self.plants.items() if now - st.last_seen > EXPIRE_S]:
            del self.plants[key]
            self.counts["expired"] += 1
        self.refusals.sweep(now)
        self._next_sweep = now + SWEEP_S

    def stats(self) -> dict[str, Any]:
        """The session's counters (the adapter adds its own; see ``RemoteServer.stats``).

        ``applied`` counts the periods the PI ran: on a measurement (``actual``), on its
        estimates after the waiting time (``predicted``), or with nothing to send
        (``fallback``, DD-NP with ``skip``). ``sensing`` is what the measurements carry
        (``"state"`` or ``"output"``), ``estimator`` the kind each plant's controller runs
        (``None``: none).
        """
        cs = self.channel.stats
        c = self.counts
        est = self.system.estimator
        return {
            "received": cs.received,
            "accepted": cs.accepted,
            "rejected": dict(sorted(cs.rejected.items())),
            "applied": {s: c[f"applied_{s}"] for s in ("actual", "predicted", "fallback")},
            "gaps": cs.gaps,
            "insecure": self.key is None,
            "strategy": self.strategy.name,
            "sensing": self.system.sensor.measures,
            "estimator": None if not self._estimates or est is None else est.kind,
            "session": self.session_id,
            "wait_lr_s": self.wait,
            "packets": {k: c[k] for k in ("recv_lr", "sent_rl", "stale_lr", "timeouts")},
            "sessions": c["sessions"],
            "replaced": c["replaced"],
            **self.refusals.stats(),
            "plants": {
                f"{pid}:{sess}": {
                    "recv_lr": st.recv_lr,
                    "sent_rl": st.sent_rl,
                    "timeouts": st.timeouts,
                    "stale_lr": st.stale,
                }
                for (pid, sess), st in self.plants.items()
            },
        }
