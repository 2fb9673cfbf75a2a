"""Fit a whole trace: the delay law and both links' losses.

>>> from dualrate.scenarios import load_scenario
>>> tr = Trace.from_realisation(load_scenario("paper").realise(1, n_periods=2000))
>>> fit = fit_network(tr, em=False)
>>> round(fit.delay.exponential.eta, 3), fit.lr.max_consecutive <= 3
(0.04, True)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dualrate.fit.delay import DelayFit, fit_delay
from dualrate.fit.loss import LinkFit, fit_link
from dualrate.fit.trace import Trace


@dataclass(frozen=True)
class NetworkFit:
    """Delay law and per-link losses fitted to one trace.

    Attributes
    ----------
    n_periods : int
        Rows of the trace.
    delay : DelayFit
        Fitted round-trip delay laws (over the completed round trips).
    lr, rl : LinkFit
        Losses of the measurement and control links.
    """

    n_periods: int
    delay: DelayFit
    lr: LinkFit
    rl: LinkFit

    def to_dict(self) -> dict[str, Any]:
        """The ``fit-network --json`` document."""
        return {
            "n_periods": self.n_periods,
            "delay": self.delay.to_dict(),
            "p_lr": self.lr.p,
            "p_rl": self.rl.p,
            "max_consecutive_lr": self.lr.max_consecutive,
            "max_consecutive_rl": self.rl.max_consecutive,
            "gilbert_elliott": {
                "naming": "netem gemodel: p = P(good->bad), r = P(bad->good), "
                "1-h = loss in bad, 1-k = loss in good",
                "lr": {"simple": self.lr.simple.to_dict(), "em": _em(self.lr)},
                "rl": {"simple": self.rl.simple.to_dict(), "em": _em(self.rl)},
            },
            "links": {"lr": self.lr.to_dict(), "rl": self.rl.to_dict()},
        }


def _em(link: LinkFit) -> dict[str, Any] | None:
    return None if link.em is None else link.em.to_dict()


def fit_network(trace: Trace, *, em: bool = True, max_iter: int = 200) -> NetworkFit:
    """Fit the delay law and both links of ``trace``.

    Raises
    ------
    ValueError
        No completed round trip, or a link with no known flag.
    """
    return NetworkFit(
        len(trace),
        fit_delay(trace.network_tau),
        fit_link(trace.lr_lost, em=em, max_iter=max_iter),
        fit_link(trace.rl_lost, em=em, max_iter=max_iter),
    )
