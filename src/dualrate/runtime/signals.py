"""SIGINT and SIGTERM as a stop flag, for the runtime's loops."""

from __future__ import annotations

import signal
from types import FrameType
from typing import Any


class StopFlag:
    """Becomes true on SIGINT or SIGTERM once :meth:`install` ran (main thread only);
    :meth:`restore` gives both signals back the handlers they had.

    >>> f = StopFlag()
    >>> f(), f.set(), f()
    (False, None, True)
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._set = False
        self._before: dict[int, Any] = {}

    def __call__(self) -> bool:
        return self._set

    def set(self, signum: int | None = None, frame: FrameType | None = None) -> None:
        self._set, self.signum = True, signum

    def install(self) -> StopFlag:
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._before[signum] = signal.signal(signum, self.set)
        return self

    def restore(self) -> None:
        """Put back the handlers :meth:`install` replaced (a command run in-process, as the
        tests and notebooks do, leaves none of its own behind); once is enough."""
        while self._before:
            signum, handler = self._before.popitem()
            signal.signal(signum, handler)
