"""SIGINT and SIGTERM as a stop flag, for the runtime's loops."""

from __future__ import annotations

import signal
from types import FrameType


class StopFlag:
    """Becomes true on SIGINT or SIGTERM once :meth:`install` ran (main thread only).

    >>> f = StopFlag()
    >>> f(), f.set(), f()
    (False, None, True)
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._set = False

    def __call__(self) -> bool:
        return self._set

    def set(self, signum: int | None = None, frame: FrameType | None = None) -> None:
        self._set, self.signum = True, signum

    def install(self) -> StopFlag:
        signal.signal(signal.SIGINT, self.set)
        signal.signal(signal.SIGTERM, self.set)
        return self
