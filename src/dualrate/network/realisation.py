"""A network realisation: per sensor period, the two loss flags and the round-trip delay.

The same object is drawn from a :class:`~dualrate.network.model.NetworkModel` or read from
a recorded trace CSV with columns ``k,lr_lost,rl_lost,tau``; ``tau`` (s) is empty where
the control packet did not arrive.

>>> r = Realisation.ideal(3)
>>> r.lr_lost.tolist(), r.tau.tolist()
([False, False, False], [0.0, 0.0, 0.0])
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from dualrate.errors import InputError

TRACE_COLUMNS = ("k", "lr_lost", "rl_lost", "tau")


@dataclass(frozen=True)
class Realisation:
    """Losses and delays of ``n`` sensor periods.

    Attributes
    ----------
    lr_lost, rl_lost : ndarray of bool
        Measurement (local -> remote) and control (remote -> local) packet lost.
    tau : ndarray of float
        Round-trip delay of period k, s, rounded to the basic period; NaN where unknown.
    """

    lr_lost: npt.NDArray[np.bool_]
    rl_lost: npt.NDArray[np.bool_]
    tau: npt.NDArray[np.float64]

    def __post_init__(self) -> None:
        if not (len(self.lr_lost) == len(self.rl_lost) == len(self.tau)):
            raise ValueError("realisation: arrays differ in length")

    def __len__(self) -> int:
        return len(self.tau)

    @classmethod
    def ideal(cls, n: int) -> Realisation:
        """No loss and no delay."""
        z = np.zeros(n, dtype=bool)
        return cls(z, z.copy(), np.zeros(n))

    def arrives(self, k: int) -> bool:
        """Whether a control packet reaches the actuator in period k."""
        return not self.rl_lost[k]

    def runs(self, link: str = "rl") -> list[tuple[int, int]]:
        """``(start, length)`` of each run of consecutive losses on a link."""
        lost = self.rl_lost if link == "rl" else self.lr_lost
        out, start = [], None
        for i, v in enumerate(lost.tolist() + [False]):
            if v and start is None:
                start = i
            elif not v and start is not None:
                out.append((start, i - start))
                start = None
        return out

    def truncated(self, n: int) -> Realisation:
        """The first ``n`` periods."""
        return Realisation(self.lr_lost[:n], self.rl_lost[:n], self.tau[:n])

    def write_csv(self, path: str | Path) -> None:
        """Write the trace format ``k,lr_lost,rl_lost,tau``."""
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(TRACE_COLUMNS)
            for k in range(len(self)):
                tau = "" if self.rl_lost[k] or math.isnan(self.tau[k]) else f"{self.tau[k]:.6f}"
                w.writerow([k, int(self.lr_lost[k]), int(self.rl_lost[k]), tau])

    @classmethod
    def read_csv(cls, path: str | Path) -> Realisation:
        """Read a trace; raises :class:`InputError` naming the field on bad content."""
        name = str(path)
        try:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
                header = rows[0].keys() if rows else []
        except OSError as exc:
            raise InputError(name, "file", exc.strerror or "cannot be read") from None
        for col in TRACE_COLUMNS:
            if col not in header:
                raise InputError(name, col, "missing column")
        if not rows:
            raise InputError(name, "k", "no rows")
        lr: list[bool] = []
        rl: list[bool] = []
        tau: list[float] = []
        for i, row in enumerate(rows, start=2):
            try:
                k = int(row["k"])
            except (TypeError, ValueError):
                raise InputError(name, "k", f"line {i}: not an integer") from None
            if k != i - 2:
                raise InputError(name, "k", f"line {i}: expected k = {i - 2}, got {k}")
            for col, dest in (("lr_lost", lr), ("rl_lost", rl)):
                v = (row[col] or "").strip()
                if v not in ("0", "1"):
                    raise InputError(name, col, f"line {i}: must be 0 or 1")
                dest.append(v == "1")
            v = (row["tau"] or "").strip()
            if v == "":
                if not rl[-1]:
                    raise InputError(name, "tau", f"line {i}: empty, but the packet arrived")
                tau.append(math.nan)
                continue
            try:
                x = float(v)
            except ValueError:
                raise InputError(name, "tau", f"line {i}: not a number") from None
            if not math.isfinite(x):
                raise InputError(name, "tau", f"line {i}: not a finite number")
            if x < 0:
                raise InputError(name, "tau", f"line {i}: negative delay")
            tau.append(x)
        return cls(np.array(lr, dtype=np.bool_), np.array(rl, dtype=np.bool_), np.array(tau))
