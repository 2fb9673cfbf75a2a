"""Process settings for the real-time loops: a real-time scheduling class, no GC pauses.

On a shared machine an ordinary process is preempted for milliseconds by whatever else
runs; ``SCHED_FIFO`` at a modest priority makes the kernel run the loop as soon as its
timer fires (the loops sleep between deadlines, so they cannot starve the machine).
Needs ``CAP_SYS_NICE``; without it the run goes on at normal priority and says so.
"""

from __future__ import annotations

import gc
import os


def enter_realtime(priority: int) -> str:
    """Ask for ``SCHED_FIFO`` at ``priority`` (0: leave the scheduler alone); freeze the GC.

    Returns what was obtained, for the stats: ``"fifo:<priority>"``, ``"normal"``, or
    ``"normal (<reason>)"``.
    """
    gc.collect()
    gc.freeze()  # objects alive now are never scanned again; the loops allocate little
    if priority <= 0:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return f"normal ({getattr(exc, 'strerror', None) or exc})"
    return f"fifo:{priority}"


def rt_priority_available() -> int:
    """10 when this process may use SCHED_FIFO, else 0."""
    try:
        param = os.sched_param(10)
        old = os.sched_getscheduler(0)
        old_param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
        os.sched_setscheduler(0, old, old_param)
        return 10
    except (AttributeError, OSError):
        return 0
