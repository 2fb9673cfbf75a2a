"""The remote side as a sans-I/O session: many plants, each keyed by plant id and session.

:class:`RemoteSession` answers each measurement at once, to the address it came from, with
the control packet of that plant's remote controller (slow PI + prediction stage + packet
generator), a row of a :class:`~dualrate.runtime.remote_table.ControllerTable`. The
datagrams read together (:meth:`~RemoteSession.receive_datagrams`) are answered as one
batch. When a plant's measurement of period k has not arrived within the waiting time
``tau^lr_max`` after its expected arrival, the session's timer fires
(:meth:`~RemoteSession.handle_timer`, a batch of expiries) and that plant gets the packet
built from its estimates (``on_timeout``). It takes datagrams, their addresses and ``now``,
and hands back the datagrams to send with their addresses
(:meth:`~RemoteSession.datagrams_to_send`) and its next deadline
(:meth:`~RemoteSession.get_timer`); it never reads a clock, sleeps or touches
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
plant id whose owner is *live* (a measurement obeyed within
:data:`~dualrate.runtime.remote_plants.LIVE_PERIODS` NT, and at least
:data:`~dualrate.runtime.remote_plants.LIVE_MIN_S`) as ``owned``; both are answered with a
refusal the local reads (:mod:`~dualrate.runtime.refusals`). A plant's new session after
that (its local restarted) replaces the old session's controller. The estimator's and
prediction stage's matrices are computed once.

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

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.protocol import MEASUREMENT, REFUSE_MISMATCH, Datagram, encode_control
from dualrate.runtime.refusals import Refusals
from dualrate.runtime.remote_plants import (
    CATCH_UP_MAX,
    EXPIRE_S,
    LIVE_MIN_S,
    LIVE_PERIODS,
    SILENT_PERIODS,
    SWEEP_S,
    TIMER_BATCH,
    PlantKey,
    PlantState,
    Waits,
)
from dualrate.runtime.remote_table import ControllerTable
from dualrate.strategies import Strategy
from dualrate.system import System

_Work = tuple[PlantState, PlantKey, int, Datagram]  # plant, key, first period unanswered, datagram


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
    systems : mapping or None
        The system of some plant ids (``{plant_id: System}``, e.g. the two axes of
        Figure 12, :data:`~dualrate.scenarios.axes.AXIS_PLANT_IDS`), each with a table of its
        own; the other plant ids have ``system``. The timing, the controller and the
        sensor must be ``system``'s.
    log : callable or None
        Receives one line per refused session and per address failing authentication.

    Attributes
    ----------
    plants : dict
        :class:`PlantState` by ``(plant_id, session)``.
    table : ControllerTable
        The controllers of the plants with ``system``, one row each (``PlantState.row``);
        a plant id of ``systems`` has its row in ``tables[plant_id]``.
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
        systems: Mapping[int, System] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if not time_scale > 0:
            raise ValueError("time_scale: must be positive")
        config = system.config
        for pid, other in (systems or {}).items():
            if other.config != config or other.sensor != system.sensor:
                raise ValueError(f"systems: plant {pid}: config and sensor must be the remote's")
        self.system = system
        self.config = config
        self.strategy = strategy
        self.key = key
        self.session_id = session_id
        LN, live = config.timing.steps_per_period, self._owner_live
        self.channel = BlackChannel(key, MEASUREMENT, steps_per_period=LN, owner_live=live)
        fingerprint = Fingerprint.of(system, strategy)
        self.refusals = Refusals(fingerprint, session_id=session_id, key=key, log=log)
        self._now = 0.0
        self.period = config.timing.NT * time_scale
        self.wait = wait_lr * time_scale
        self.plants: dict[PlantKey, PlantState] = {}
        self.counts: Counter[str] = Counter()
        self._waits = Waits(self.plants)
        self._outbox: list[tuple[int, int, int, tuple[float, ...], bool, Any]] = []
        self._next_sweep: float | None = None
        self.table = ControllerTable(system, strategy)
        self.tables = {pid: ControllerTable(o, strategy) for pid, o in (systems or {}).items()}
        self._estimates = self.table.estimator is not None
        self._needs_state = None if self.table.predictor is None else system.model.order
        self._retired: list[tuple[int, int]] = []  # (plant id, row)
        self._key_of: dict[int, PlantKey] = {}  # plant id -> its key in plants

    # -- time ------------------------------------------------------------------------------
    def get_timer(self) -> float | None:
        """The next waiting time to expire (session time), or ``None`` when none runs (a
        measurement that came in time leaves no wait: :class:`Waits`)."""
        return self._waits.next()

    def handle_timer(self, now: float) -> None:
        """Waiting times expired (:meth:`get_timer` ``<= now``): send each plant its
        estimated packet, as one batch of at most :data:`TIMER_BATCH` (one per plant), so
        that the adapter can go back to its socket between them."""
        self._sweep(now)
        for table, part in self._by_table(self._waits.due(now, TIMER_BATCH)):
            sending, u_pi = table.on_timeouts(
                np.array([st.row for st, _, _ in part]), np.array([k for _, _, k in part])
            )
            for (st, key, k), send, u in zip(part, sending.tolist(), u_pi.tolist(), strict=True):
                st.timeouts += 1
                self.counts["timeouts"] += 1
                if send:
                    self._queue(st, key, k, tuple(u), measured=False)
                    self.counts["applied_predicted"] += 1
                else:
                    self.counts["applied_fallback"] += 1
                st.next_k = k + 1
                st.silent += 1
                if st.silent < SILENT_PERIODS:
                    self._schedule(st, key, k + 1)
        self._release()

    # -- datagrams -------------------------------------------------------------------------
    def receive_datagram(self, data: bytes, addr: Any, now: float) -> None:
        """A datagram arrived from ``addr`` at ``now`` (session time): a batch of one."""
        self.receive_datagrams(((data, addr),), now)

    def receive_datagrams(self, batch: Sequence[tuple[bytes, Any]], now: float) -> None:
        """The datagrams ``(data, addr)`` read together by ``now`` (session time), in their
        order of arrival: each is admitted in turn, then every admitted measurement is
        answered by one call of the table (a plant's second measurement by a second)."""
        self._now = now
        self._sweep(now)
        work = [w for data, addr in batch if (w := self._admit(data, addr, now)) is not None]
        while work:
            seen: set[int] = set()
            n = 0
            while n < len(work) and id(work[n][0]) not in seen:
                seen.add(id(work[n][0]))
                n += 1
            for table, part in self._by_table(work[:n]):
                self._answer(table, part)
            work = work[n:]
        self._release()

    def _admit(self, data: bytes, addr: Any, now: float) -> _Work | None:
        """One datagram through the black channel and the plant's books: what to answer."""
        try:
            d = self.channel.accept(data)
        except Rejected as exc:
            self.refusals.rejected(exc, data, addr, now, self._known_addr)
            return None
        if d.fingerprint != self.refusals.digest:
            self.channel.revoke("mismatch")
            if (d.plant_id, d.session) not in self.plants:  # else corrupted (no key): drop
                self.refusals.refuse(d, addr, REFUSE_MISMATCH, now)
            return None
        self.refusals.accepted_from(addr)
        if not self._fits(d):
            self.channel.revoke("sensing")
            return None
        key = (d.plant_id, d.session)
        st = self.plants.get(key)
        if st is None:
            # A new session of this plant (the local restarted): the black channel now
            # refuses the old one, so its controller is dropped too.
            if (old := self._key_of.get(d.plant_id)) is not None:
                self._forget(old)
                self.counts["replaced"] += 1
        if st is None or d.k - st.next_k > CATCH_UP_MAX:
            if st is not None:
                self._forget(key)
            st = PlantState(self._table(d.plant_id).add(d.k), addr, d.k)
            st.seq = self.refusals.seq_of(*key)
            self.plants[key], self._key_of[d.plant_id] = st, key
            self.counts["sessions"] += 1
        st.addr, st.last_seen = addr, now
        st.recv_lr += 1
        self.counts["recv_lr"] += 1
        if d.k < st.next_k:
            # After its waiting time (unacceptable delay): the estimated packet went instead.
            st.stale += 1
            self.counts["stale_lr"] += 1
            self.channel.revoke("late")
            return None
        first = st.next_k
        self.counts["applied_actual"] += 1
        st.next_k, st.silent = d.k + 1, 0
        st.arrived(now - d.k * self.period)
        self._schedule(st, key, d.k + 1)
        return st, key, first, d

    def _answer(self, table: ControllerTable, work: list[_Work]) -> None:
        """Answer measurements of distinct plants of ``table``, after the periods before each
        whose timeout has not fired yet (their estimates, not sent)."""
        rows, k = np.array([(w[0].row, w[3].k) for w in work]).T
        if any(first < d.k for _, _, first, d in work):
            behind = k - np.array([w[2] for w in work])
            while (late := behind > 0).any():
                table.on_timeouts(rows[late], k[late] - behind[late])
                behind[late] -= 1
        ds = [w[3] for w in work]
        y, u_last = np.array([(d.y, d.u_last) for d in ds]).T
        x = np.array([d.x for d in ds]) if table.predictor else np.zeros((len(ds), 0))
        applied = table.applied([d.applied for d in ds]) if table.estimator else None
        u_pi = table.on_measurements(rows, k, y, x, u_last, applied)
        for (st, key, _, d), u in zip(work, u_pi.tolist(), strict=True):
            self._queue(st, key, d.k, tuple(u), measured=True)

    def datagrams_to_send(self, now: float) -> list[tuple[bytes, Any]]:
        """The queued control packets with their addresses, encoded with ``sent_at = now``;
        the queue is emptied."""
        sid, key = self.session_id, self.key
        out = [
            (encode_control(plant_id=p, session=sid, seq=q, k=k, sent_at=now, u_pi=u, measured=m,
                            key=key), addr)
            for p, q, k, u, m, addr in self._outbox
        ]  # fmt: skip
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
        prediction stage (``_needs_state``; ``None``: none); the PI needs the output only."""
        if self._estimates:
            return bool(d.applied)
        return self._needs_state is None or len(d.x) == self._needs_state

    def _queue(
        self, st: PlantState, key: PlantKey, k: int, u_pi: tuple[float, ...], measured: bool
    ) -> None:
        self._outbox.append((key[0], st.seq, k, u_pi, measured, st.addr))
        st.seq = (st.seq + 1) & 0xFFFFFFFF
        st.sent_rl += 1
        self.counts["sent_rl"] += 1

    def _table(self, plant_id: int) -> ControllerTable:
        return self.tables.get(plant_id, self.table)

    def _by_table(self, items: list[Any]) -> list[tuple[ControllerTable, list[Any]]]:
        """``items`` (led by a plant's key) split by their plants' tables, in order."""
        parts: dict[int, list[Any]] = {}
        for it in items:
            parts.setdefault(it[1][0] if it[1][0] in self.tables else -1, []).append(it)
        return [(self.tables.get(pid, self.table), part) for pid, part in parts.items()]

    def _forget(self, key: PlantKey) -> None:
        """Drop a plant; its row is released once the current batch is answered."""
        self._retired.append((key[0], self.plants.pop(key).row))
        if self._key_of.get(key[0]) == key:
            del self._key_of[key[0]]

    def _release(self) -> None:
        for pid, row in self._retired:
            self._table(pid).release(row)
        self._retired.clear()

    def _schedule(self, st: PlantState, key: PlantKey, k: int) -> None:
        self._waits.add(st.base + k * self.period + self.wait, key, k)

    def _sweep(self, now: float) -> None:
        """Forget the plants silent for :data:`EXPIRE_S` (looked for every :data:`SWEEP_S`)."""
        if self._next_sweep is None:
            self._next_sweep = now + SWEEP_S
        if now < self._next_sweep:
            return
        for key in [k for k, st in self.plants.items() if now - st.last_seen > EXPIRE_S]:
            self._forget(key)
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
            "plants": {f"{pid}:{sess}": st.counters() for (pid, sess), st in self.plants.items()},
        }
