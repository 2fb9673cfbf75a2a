"""What a run of the local side leaves behind: per-period records, the log, the stats.

:class:`PeriodRecord` is one sensor period as the local session saw it; :class:`LoopFigures`
holds what only the socket adapter measures (the wall clock, the socket's errors);
:func:`local_report` puts both into a :class:`LocalReport`, whose ``stats`` are what
``dualrate local --stats`` writes.

Examples
--------
>>> r = PeriodRecord(k=0, t=0.0, r=0.05, y=0.0)
>>> (r.source, r.rl_lost, r.lr_lost)
('fallback', True, None)
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dualrate.network.realisation import Realisation
from dualrate.runtime.stats import percentiles_ms

if TYPE_CHECKING:
    from dualrate.runtime.local_session import LocalSession

LOG_COLUMNS = ("k", "t", "r", "y", "source", "tau", "lr_lost", "rl_lost")


@dataclass
class PeriodRecord:
    """One sensor period as the local side saw it (scenario time).

    ``tau`` is NaN and ``rl_lost`` true when no control packet for k arrived within the
    period; ``lr_lost`` is ``None`` when unknown (the control packet, which says whether the
    measurement reached the remote, was lost too). ``y`` is the position the measurement
    carried (the sensor's reading of the plant's output: quantised and noisy as the
    scenario's sensor reads it), NaN until the sample is taken.
    """

    k: int
    t: float
    r: float
    y: float = math.nan
    source: str = "fallback"
    tau: float = math.nan
    lr_lost: bool | None = None
    rl_lost: bool = True


@dataclass
class LoopFigures:
    """What the socket adapter of the local side measures itself (wall clock and socket).

    Attributes
    ----------
    lateness : list of float
        Wall seconds each scheduled actuation (period start, fast tick) was written after
        its deadline.
    mono_start, mono_end : float
        Monotonic clock at scenario time 0 and at the end of the run, s.
    wall : float
        Wall seconds the run lasted.
    time_scale : float
        Wall seconds per scenario second.
    pid : int
        The process.
    sent_lr : int
        Measurements the socket took.
    send_errors : int
        Measurements the socket refused.
    refused_icmp : int
        ICMP port-unreachable errors read back (no remote at the address).
    plant_io : dict
        The plant guard's figures (:meth:`GuardedPlant.stats
        <dualrate.runtime.plant_guard.GuardedPlant.stats>`: I/O times, faults), merged
        into the stats.
    """

    lateness: list[float] = field(default_factory=list)
    mono_start: float = math.nan
    mono_end: float = math.nan
    wall: float = 0.0
    time_scale: float = 1.0
    pid: int = 0
    sent_lr: int = 0
    send_errors: int = 0
    refused_icmp: int = 0
    plant_io: dict[str, Any] = field(default_factory=dict)


@dataclass
class LocalReport:
    """What a run of the local side produced."""

    records: list[PeriodRecord]
    lateness: list[float]
    stats: dict[str, Any]
    events: list[tuple[float, float]] = field(default_factory=list)
    fallbacks: list[tuple[int, str]] = field(default_factory=list)

    def realisation(self) -> Realisation:
        """The network trace of the run (an unknown ``lr_lost`` is taken as delivered)."""
        return Realisation(
            np.array([bool(r.lr_lost) for r in self.records], dtype=bool),
            np.array([r.rl_lost for r in self.records], dtype=bool),
            np.array([r.tau for r in self.records], dtype=float),
        )

    def write_log(self, path: str | Path) -> None:
        """One row per sensor period: ``k,t,r,y,source,tau,lr_lost,rl_lost`` (:func:`log_row`)."""
        with open(path, "w", newline="", encoding="utf-8") as f:
            f.write(",".join(LOG_COLUMNS) + "\n")
            f.writelines(log_row(r) for r in self.records)


def log_row(r: PeriodRecord) -> str:
    """One line of the per-period log (:data:`LOG_COLUMNS`; LF, as the library's other CSVs).

    >>> log_row(PeriodRecord(k=0, t=0.0, r=0.05, y=0.001, source="actual", tau=0.012,
    ...                      lr_lost=False, rl_lost=False))
    '0,0.000000,0.05,0.001,actual,0.012000,0,0\\n'
    """
    lr = "" if r.lr_lost is None else str(int(r.lr_lost))
    tau = "" if math.isnan(r.tau) else f"{r.tau:.6f}"
    cells = (str(r.k), f"{r.t:.6f}", f"{r.r:.9g}", f"{r.y:.9g}", r.source, tau, lr)
    return ",".join((*cells, str(int(r.rl_lost)))) + "\n"


def longest_missing_run(records: list[PeriodRecord]) -> int:
    """The most consecutive periods without a control packet.

    >>> longest_missing_run([PeriodRecord(k, 0.0, 0.0, rl_lost=k in (1, 2)) for k in range(4)])
    2
    """
    run = longest = 0
    for r in records:
        run = run + 1 if r.rl_lost else 0
        longest = max(longest, run)
    return longest


def local_stats(session: LocalSession, loop: LoopFigures) -> dict[str, Any]:
    """The ``--stats`` of a local run: the session's counts and the adapter's figures."""
    recs = session.records
    taus = [r.tau for r in recs if not r.rl_lost]
    cs = session.channel.stats
    applied = {s: session.applied[s] for s in ("actual", "predicted", "fallback")}
    if session.actuator.kind == "dd" or not session.strategy.prediction:
        applied["held"] = session.applied["held"]
    return {
        "received": cs.received,
        "accepted": cs.accepted,
        "rejected": dict(sorted(cs.rejected.items())),
        "applied": applied,
        "gaps": cs.gaps,
        "sessions": cs.sessions,
        "insecure": session.key is None,
        "fallback": session.config.fallback,
        "fallback_changes": [{"k": k, "change": c} for k, c in session.fallbacks],
        "longest_missing_run": longest_missing_run(recs),
        "mono_start": loop.mono_start,
        "mono_end": loop.mono_end,
        "strategy": session.strategy.name,
        "sensing": session.sensor.measures,
        "plant_id": session.plant_id,
        "session": session.session_id,
        "pid": loop.pid,
        "periods": len(recs),
        "time_scale": loop.time_scale,
        "wall_s": round(loop.wall, 3),
        "packets": {
            "sent_lr": loop.sent_lr,
            "recv_rl": session.recv_rl,
            "recv_rl_late": cs.rejected.get("late", 0),
            "applied_rl": len(taus),
            "refused_icmp": loop.refused_icmp,
            "send_errors": loop.send_errors,
        },
        "lateness_ms": percentiles_ms(loop.lateness),
        "tau_ms": percentiles_ms(taus),
        "sources": dict(Counter(r.source for r in recs)),
        "lr_lost_known": sum(1 for r in recs if r.lr_lost),
        "rl_lost": sum(1 for r in recs if r.rl_lost),
        "remote_answered": session.recv_rl > 0,
        **loop.plant_io,
        "refusal": session.refusal,
    }


def local_report(
    session: LocalSession, loop: LoopFigures, events: list[tuple[float, float]] | None = None
) -> LocalReport:
    """The report of a run so far; ``events`` are the plant's ``(now, u)`` writes."""
    return LocalReport(
        list(session.records),
        list(loop.lateness),
        local_stats(session, loop),
        list(events or []),
        list(session.fallbacks),
    )
