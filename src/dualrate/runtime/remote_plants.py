"""A plant's books at the remote: :class:`PlantState`, the session's limits, its waiting
time for a measurement (:func:`default_wait_lr`) and the plants' waits (:class:`Waits`).

:class:`~dualrate.runtime.remote_session.RemoteSession` keeps one :class:`PlantState` per
``(plant_id, session)``: its row of the controller table, where to answer, the period it
expects next, the arrivals it learns the period grid from, and its counters.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from dualrate.config import ControllerConfig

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

TIMER_BATCH = 1024
"""Expired waiting times answered by one call of
:meth:`~dualrate.runtime.remote_session.RemoteSession.handle_timer`, at most."""

PlantKey = tuple[int, int]
"""``(plant_id, session)`` of one local."""


@dataclass
class PlantState:
    """One plant's controller (its row of the session's table) and counters at the remote."""

    row: int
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

    def counters(self) -> dict[str, int]:
        """The plant's packet counters, as the remote's stats give them."""
        return {
            "recv_lr": self.recv_lr,
            "sent_rl": self.sent_rl,
            "timeouts": self.timeouts,
            "stale_lr": self.stale,
        }

    base: float = math.inf
    """The period grid's origin learnt from the arrivals: the earliest ``a_m - m NT`` of
    :attr:`offsets` (:meth:`arrived` keeps it)."""

    def arrived(self, offset: float) -> None:
        """A measurement's ``a_m - m NT``: into :attr:`offsets` (the last 16), and
        :attr:`base` their minimum again (recomputed only when the minimum leaves)."""
        offsets = self.offsets
        leaving = offsets[0] if len(offsets) == offsets.maxlen else None
        offsets.append(offset)
        if leaving is not None and leaving == self.base:
            self.base = min(offsets)
        elif offset < self.base:
            self.base = offset


class Waits:
    """The plants' waiting times: a heap of ``(deadline, order, key, k)``, one pushed per
    period a plant waits for (:meth:`add`). An entry is live while its plant, still in
    ``plants``, waits for that period (``next_k == k``); a measurement that came in time
    leaves its entry stale, and :meth:`next` drops the stale ones at the top, so that they
    do not wake the adapter for nothing.

    >>> plants = {(1, 5): PlantState(row=0, addr=None, next_k=3)}
    >>> w = Waits(plants)
    >>> w.add(1.0, (1, 5), 2); w.add(2.0, (1, 5), 3)
    >>> w.next()  # period 2 is answered (next_k = 3): its wait is dropped
    2.0
    >>> [(k, st.row) for st, _, k in w.due(2.5, 10)], w.next()
    ([(3, 0)], None)
    """

    def __init__(self, plants: dict[PlantKey, PlantState]) -> None:
        self._plants = plants
        self._heap: list[tuple[float, int, PlantKey, int]] = []
        self._n = 0

    def add(self, deadline: float, key: PlantKey, k: int) -> None:
        """The plant of ``key`` waits for period ``k`` until ``deadline``."""
        self._n += 1
        heapq.heappush(self._heap, (deadline, self._n, key, k))

    def next(self) -> float | None:
        """The earliest live deadline, or ``None`` when no plant waits."""
        heap, plants = self._heap, self._plants
        while heap:
            _, _, key, k = heap[0]
            st = plants.get(key)
            if st is not None and st.next_k == k:
                return heap[0][0]
            heapq.heappop(heap)
        return None

    def due(self, now: float, limit: int) -> list[tuple[PlantState, PlantKey, int]]:
        """The live waits expired by ``now``, removed, in deadline order: at most ``limit``,
        and at most one per plant (a plant's next period waits for the next call)."""
        items: list[tuple[PlantState, PlantKey, int]] = []
        seen: set[int] = set()
        heap, plants = self._heap, self._plants
        while heap and heap[0][0] <= now and len(items) < limit:
            key, k = heap[0][2], heap[0][3]
            st = plants.get(key)
            if st is not None and id(st) in seen:
                break
            heapq.heappop(heap)
            if st is None or st.next_k != k:
                continue
            seen.add(id(st))
            items.append((st, key, k))
        return items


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
