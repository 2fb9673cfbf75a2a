"""What many runs will cost, told before they start: the memory their results take, and the time.

The statistics of ``montecarlo`` and ``sweep`` are percentiles of every run's indexes, so
the per-run results are kept until the end (a stream of percentiles would not give the same
numbers). :func:`result_bytes` is what they take: six float64 arrays (E, O, J1, J2 and the
extremes) per simulated strategy, plus three more float64 per run while the statistics are
taken (the concatenation of a chunk and the copies of the percentiles). With every strategy
(four simulated) that is 216 B a run, as measured on a growing run (about 210 B a run).
:func:`check_memory` refuses, before any run, a number of runs whose results would not fit
in the memory the machine has available; :func:`probe` times a few chunks of runs for the
ETA (:class:`RunCost`), and :class:`FirstChunkEta` tells it from the first chunk's own
periods as they run, at no cost.

Examples
--------
>>> result_bytes(1000, ["dd-p"])  # nominal, dd-np and dd-p are simulated
168000
>>> check_memory(10**12, ["di-p"], available=8 * 2**30)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
dualrate.errors.InputError: --runs: runs: 10^12 runs need about 168 TB for their results ...
>>> format_duration(4000.0)
'1 h 07 min'
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from dualrate.errors import InputError

if TYPE_CHECKING:  # the refusal comes before the engine is imported
    from dualrate.network.model import NetworkModel
    from dualrate.system import System

ARRAYS_PER_STRATEGY = 6
"""float64 results kept per run and simulated strategy (E, O, J1, J2, ymax, ymin)."""
ARRAYS_WHILE_SUMMARISED = 3
"""float64 per run taken on top while a chunk is appended and the percentiles are taken."""


def simulated(strategies: Sequence[str]) -> list[str]:
    """The strategies a run simulates: the asked ones, with nominal and DD-NP (the
    references of E, O and J1, J2)."""
    return list(dict.fromkeys(["nominal", "dd-np", *strategies]))


def result_bytes(runs: int, strategies: Sequence[str]) -> int:
    """Bytes the results of ``runs`` runs take at their peak (see the module's note)."""
    per_run = 8 * (ARRAYS_PER_STRATEGY * len(simulated(strategies)) + ARRAYS_WHILE_SUMMARISED)
    return runs * per_run


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation: ``MemAvailable`` of ``/proc/meminfo``
    (else the free physical pages), and no more than this process's memory cgroup has
    left under its limit (:func:`cgroup_room`, as in a container); ``None`` where none of
    them is known."""
    have: int | None = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    have = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if have is None:
        try:
            have = int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
        except (AttributeError, ValueError, OSError):
            pass
    room = cgroup_room()
    if room is None:
        return have
    return room if have is None else min(have, room)


def cgroup_room(proc_cgroup: str = "/proc/self/cgroup", root: str = "/sys/fs/cgroup") -> int | None:
    """Bytes this process's memory cgroup has left under its limit (limit minus usage), or
    ``None`` when it has no limit or none can be read. cgroup v2: ``memory.max`` and
    ``memory.current`` of the ``0::`` path; v1: ``memory.limit_in_bytes`` and
    ``memory.usage_in_bytes`` of the ``memory`` controller's path."""
    try:
        with open(proc_cgroup) as f:
            lines = [line.rstrip("\n").split(":", 2) for line in f]
    except OSError:
        return None
    places = []
    for parts in lines:
        if len(parts) != 3:
            continue
        _, controllers, path = parts
        rel = path.lstrip("/")
        if controllers == "":
            places.append((os.path.join(root, rel), "memory.max", "memory.current"))
        elif "memory" in controllers.split(","):
            places.append(
                (
                    os.path.join(root, "memory", rel),
                    "memory.limit_in_bytes",
                    "memory.usage_in_bytes",
                )
            )
    for folder, limit_file, usage_file in places:
        try:
            with open(os.path.join(folder, limit_file)) as f:
                limit_text = f.read().strip()
            with open(os.path.join(folder, usage_file)) as f:
                usage = int(f.read().strip())
        except (OSError, ValueError):
            continue
        if limit_text == "max":
            continue
        try:
            limit = int(limit_text)
        except ValueError:
            continue
        if limit >= 1 << 60:  # v1's "no limit": the largest page-aligned 64-bit number
            continue
        return max(0, limit - usage)
    return None


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


def _count(n: int) -> str:
    e = int(math.log10(n)) if n > 0 else 0
    return f"10^{e}" if n == 10**e and e >= 6 else str(n)


def check_memory(
    runs: int,
    strategies: Sequence[str],
    *,
    concurrent: int = 1,
    flag: str = "--runs",
    available: int | None = None,
) -> int:
    """The bytes the results of ``concurrent`` sets of ``runs`` runs take; raises
    :class:`InputError` on ``flag`` when that passes the available memory
    (``available``, default :func:`available_memory`), with the estimate and the most runs
    that would fit."""
    need = concurrent * result_bytes(runs, strategies)
    have = available_memory() if available is None else available
    if have is not None and need > have:
        fit = have // max(1, concurrent * result_bytes(1, strategies))
        sets = f" x {concurrent} at once" if concurrent > 1 else ""
        raise InputError(
            flag,
            flag.lstrip("-"),
            f"{_count(runs)} runs{sets} need about {_size(need)} for their results "
            f"({_size(result_bytes(1, strategies))} a run), more than the {_size(have)} "
            f"available; at most {fit} runs fit",
        )
    return need


@dataclass(frozen=True)
class RunCost:
    """Wall seconds a chunk of runs takes in one process: ``fixed + per_run * runs``.

    >>> RunCost(fixed=0.03, per_run=0.001).eta(runs=10_000, chunk=2500, workers=2)
    5.06
    """

    fixed: float
    per_run: float

    def eta(self, runs: int, chunk: int, workers: int) -> float:
        """Wall seconds of ``runs`` runs cut into chunks of ``chunk`` on ``workers``
        processes (whole chunks per process; the last one may be shorter)."""
        tasks = -(-runs // chunk)
        rounds = -(-tasks // workers)
        return round(rounds * (self.fixed + self.per_run * min(chunk, runs)), 6)


def probe(
    system: System,
    network: NetworkModel,
    strategies: Sequence[str],
    *,
    duration: float,
    seed: int,
    sizes: tuple[int, int] = (16, 128),
) -> RunCost:
    """Time two chunks of ``sizes`` runs (after a warm-up of 4, whose imports and caches a
    worker pays once) and fit :class:`RunCost` through them; the results are dropped."""
    from dualrate.simulate.montecarlo import simulate_runs

    def timed(n: int) -> float:
        t0 = time.perf_counter()
        simulate_runs(system, network, strategies, runs=n, duration=duration, seed=seed, chunk=n)
        return time.perf_counter() - t0

    timed(4)
    (n1, n2), t1 = sizes, timed(sizes[0])
    t2 = timed(n2)
    per_run = max(0.0, (t2 - t1) / (n2 - n1))
    return RunCost(fixed=max(0.0, t1 - per_run * n1), per_run=per_run)


class FirstChunkEta:
    """The ETA of a Monte Carlo told once from its first chunk's first periods, on stderr,
    by the process that runs the chunk (this one, or a worker: it is pickled with the task).

    :meth:`start` is called as the chunk starts, then the instance as each of its periods
    ends (as a ``progress`` callback). After ``after`` periods a process's time is
    extrapolated, ``fixed + rounds * n_periods * per_period``, with ``rounds`` the chunks
    each process runs. ``fixed`` is the time before the first period: building the engine
    (the plant's discretisations, which a process makes once) and drawing the realisation.
    A process pays it on its first chunk only: later chunks set up in about 20 ms, where the
    first took 0.27-0.36 s (measured on the paper's scenario). Counting it in every round
    made the ETA of 10,000 runs on one process 9 s against 6.2 s.

    >>> eta = FirstChunkEta("100 runs", runs=100, n_periods=50, chunk=50, workers=1)
    >>> eta.line(fixed=0.5, per_period=0.01)
    '100 runs; ETA about 2 s on 1 process(es) (from the first chunk: 10 ms a run, 0.5 s of set-up)'
    """

    def __init__(
        self, text: str, *, runs: int, n_periods: int, chunk: int, workers: int, after: int = 10
    ) -> None:
        self.text, self.runs, self.n_periods, self.after = text, runs, n_periods, after
        self.chunk, self.workers = min(chunk, runs), workers
        tasks = -(-runs // chunk)
        self.rounds = -(-tasks // workers)
        self._t0 = self._t1 = 0.0
        self._k = -1

    def start(self) -> None:
        """The chunk starts (before its realisation is drawn)."""
        self._t0, self._k = time.perf_counter(), 0

    def __call__(self, share: float) -> None:
        if self._k < 0:
            return
        self._k += 1
        if self._k == 1:
            self._t1 = time.perf_counter()
        elif self._k == min(self.after, self.n_periods):
            per_period = (time.perf_counter() - self._t1) / (self._k - 1)
            fixed = max(0.0, self._t1 - self._t0 - per_period)
            print(self.line(fixed, per_period), file=sys.stderr, flush=True)
            self._k = -1

    def line(self, fixed: float, per_period: float) -> str:
        chunk_s = self.n_periods * per_period  # after the set-up
        return (
            f"{self.text}; ETA about {format_duration(fixed + self.rounds * chunk_s)} on "
            f"{self.workers} process(es) (from the first chunk: "
            f"{chunk_s / self.chunk * 1e3:.3g} ms a run, {fixed:.2g} s of set-up)"
        )


def format_duration(seconds: float) -> str:
    """``"42 s"``, ``"12 min"``, ``"3 h 05 min"``, ``"2.5 days"``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        h, m = divmod(round(seconds / 60), 60)
        return f"{h} h {m:02d} min"
    return f"{seconds / 86400:.1f} days"
