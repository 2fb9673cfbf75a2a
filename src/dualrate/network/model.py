"""A network model: a loss model per link and a round-trip delay law, with independent streams.

>>> from dualrate.network.delay import ShiftedExponential
>>> from dualrate.network.loss import Bernoulli
>>> net = NetworkModel(Bernoulli(0.3, 3), Bernoulli(0.3, 3), ShiftedExponential(0.04, 0.01, 0.08))
>>> r = net.realise(200, seed=1, t=0.001)
>>> len(r), bool(np.nanmax(r.tau) <= 0.08)
(200, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualrate.network.delay.base import DelayLaw
from dualrate.network.loss.base import LossModel
from dualrate.network.realisation import Realisation


@dataclass(frozen=True)
class NetworkModel:
    """Losses on the lr and rl links and the round-trip delay law."""

    lr: LossModel
    rl: LossModel
    delay: DelayLaw

    def realise(self, n: int, seed: int, t: float) -> Realisation:
        """Draw ``n`` periods; each of lr, rl and delay has its own spawned stream.

        Delays are rounded to the basic period ``t``. The delay is drawn for every period;
        where the control packet is lost it is kept as NaN, as in a recorded trace.
        """
        s_lr, s_rl, s_tau = np.random.SeedSequence(seed).spawn(3)
        lr = self.lr.sample(np.random.default_rng(s_lr), n)
        rl = self.rl.sample(np.random.default_rng(s_rl), n)
        tau = np.round(self.delay.sample(np.random.default_rng(s_tau), n) / t) * t
        tau = np.where(rl, np.nan, tau)
        return Realisation(lr, rl, tau)
