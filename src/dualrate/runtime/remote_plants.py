"""A plant's books at the remote: :class:`PlantState`, and the session's limits.

:class:`~dualrate.runtime.remote_session.RemoteSession` keeps one :class:`PlantState` per
``(plant_id, session)``: its row of the controller table, where to answer, the period it
expects next, the arrivals it learns the period grid from, and its counters.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

CATCH_UP_MAX = 50
"""A measurement more than this many periods ahead of the plant's state restarts it."""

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

    @property
    def base(self) -> float:
        """The period grid's origin learnt from the arrivals (earliest ``a_m - m NT``)."""
        return min(self.offsets)
