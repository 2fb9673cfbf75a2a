"""A tolerant reader of recorded traces ``k,lr_lost,rl_lost,tau`` for network fitting.

The core :meth:`Realisation.read_csv <dualrate.network.Realisation.read_csv>` replays a
trace in a simulation, so it insists on 0 or 1 in every loss cell. A trace recorded on a
real network may not know every flag, so this reader accepts an empty loss cell as
*unknown* and keeps it as NaN. An empty ``tau`` means the round trip did not complete
(whatever the flags say); it is NaN too.

Bad content is reported as :class:`~dualrate.errors.InputError` (file, field, reason),
with the core reader's rules: a header with the four columns, at least one row, ``k``
counting 0, 1, 2, ..., loss cells empty, 0 or 1, ``tau`` empty or a finite,
non-negative number of seconds.

>>> import io
>>> tr = Trace.parse(io.StringIO("k,lr_lost,rl_lost,tau\\n0,0,0,0.05\\n1,,1,\\n"), "t.csv")
>>> tr.lr_lost.tolist(), tr.rl_lost.tolist(), tr.tau.tolist()
([0.0, nan], [0.0, 1.0], [0.05, nan])
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
import numpy.typing as npt

from dualrate.network.realisation import Realisation, read_trace

TOLERANT = ("lr_lost", "rl_lost")

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Trace:
    """A recorded trace with unknown cells kept as NaN.

    Attributes
    ----------
    lr_lost, rl_lost : ndarray of float
        1.0 where the measurement (lr) / control packet (rl) of period k was lost,
        0.0 where it arrived, NaN where the trace does not say.
    tau : ndarray of float
        Round-trip delay of period k, s; NaN where the round trip did not complete.
    source : str
        Where the trace came from (for messages).
    """

    lr_lost: FloatArray
    rl_lost: FloatArray
    tau: FloatArray
    source: str = ""

    def __post_init__(self) -> None:
        if not (len(self.lr_lost) == len(self.rl_lost) == len(self.tau)):
            raise ValueError("trace: arrays differ in length")

    def __len__(self) -> int:
        return len(self.tau)

    def link(self, name: str) -> FloatArray:
        """Loss flags of link ``"lr"`` or ``"rl"`` (NaN where unknown)."""
        if name not in ("lr", "rl"):
            raise ValueError("link: must be 'lr' or 'rl'")
        return self.lr_lost if name == "lr" else self.rl_lost

    @property
    def network_tau(self) -> FloatArray:
        """``tau`` with NaN where the measurement is known to be lost.

        In such a period the remote answered from its estimates at its waiting time
        (tau^lr_max), so the arrival time measures that wait, not the network's round trip.
        """
        return np.where(self.lr_lost == 1.0, np.nan, self.tau)

    @property
    def delays(self) -> FloatArray:
        """The network's completed round trips, s (finite entries of :attr:`network_tau`)."""
        t = self.network_tau
        return t[np.isfinite(t)]

    @classmethod
    def from_realisation(cls, real: Realisation, source: str = "") -> Trace:
        """A trace with every flag known, from a drawn or replayed realisation."""
        return cls(
            real.lr_lost.astype(np.float64),
            real.rl_lost.astype(np.float64),
            np.asarray(real.tau, dtype=np.float64).copy(),
            source,
        )

    @classmethod
    def read_csv(cls, path: str | Path) -> Trace:
        """Read a trace file; raises :class:`InputError` naming the field on bad content."""
        return cls(*read_trace(path, unknown=TOLERANT), str(path))

    @classmethod
    def parse(cls, lines: IO[str] | Iterable[str], name: str) -> Trace:
        """Parse trace text (an open file or lines); ``name`` is used in messages."""
        return cls(*read_trace(lines=lines, name=name, unknown=TOLERANT), name)
