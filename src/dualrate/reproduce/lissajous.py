"""Figure 12: 2-D Lissajous tracking by two axes sharing one network.

Both axes are driven by one measurement packet and one control packet per sensor period,
so they see the same losses and delays: each strategy runs on the *same* realisation for
X and Y. The paper identifies only the X axis, so Y uses the scenario's (X) model.

>>> from fractions import Fraction
>>> path_period(0.10, 0.15)
20.0
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from dualrate.errors import InputError
from dualrate.network.realisation import Realisation
from dualrate.references import Sinusoid
from dualrate.reproduce.montecarlo import fast_system
from dualrate.scenarios import Scenario
from dualrate.simulate import SimulationResult, simulate

LISSAJOUS_STRATEGIES = ("nominal", "dd-np", "dd-p", "di-p")


def path_period(fx: float, fy: float) -> float:
    """Period (s) of the path ``(sin 2 pi fx t, sin 2 pi fy t)``: ``1 / gcd(fx, fy)``."""
    a = Fraction(fx).limit_denominator(10_000)
    b = Fraction(fy).limit_denominator(10_000)
    g = Fraction(
        np.gcd(a.numerator * b.denominator, b.numerator * a.denominator),
        a.denominator * b.denominator,
    )
    return float(1 / g)


@dataclass(frozen=True)
class Lissajous:
    """Responses of both axes per strategy, on one realisation.

    Attributes
    ----------
    x, y : dict of SimulationResult
        Per strategy, the X and Y axis.
    period : float or None
        Period of the reference path, s (``None`` if the references are not sinusoids).
    realisation : Realisation
    """

    x: dict[str, SimulationResult]
    y: dict[str, SimulationResult]
    period: float | None
    realisation: Realisation

    def closure_error(self, strategy: str = "nominal") -> float:
        """Distance (m) between the path's last point and the point one period earlier."""
        if self.period is None:
            raise ValueError("period: the references are not periodic sinusoids")
        rx, ry = self.x[strategy], self.y[strategy]
        dt = float(rx.t[1] - rx.t[0])
        n = int(round(self.period / dt))
        if n >= len(rx.t):
            raise ValueError("duration: shorter than one period of the path")
        return float(np.hypot(rx.y[-1] - rx.y[-1 - n], ry.y[-1] - ry.y[-1 - n]))


def run(sc: Scenario, realisation: Realisation | None = None) -> Lissajous:
    """Simulate every strategy on both axes of ``sc`` (which needs a ``[reference_y]``)."""
    if sc.reference_y is None:
        raise InputError(sc.source, "reference_y", "missing table (needed for the Y axis)")
    real = realisation if realisation is not None else sc.realise()
    out: dict[str, dict[str, SimulationResult]] = {"x": {}, "y": {}}
    for axis, ref in (("x", sc.reference), ("y", sc.reference_y)):
        system = fast_system(sc, reference=ref)
        for name in LISSAJOUS_STRATEGIES:
            out[axis][name] = simulate(system, name, real, duration=sc.duration)
    period = None
    if isinstance(sc.reference, Sinusoid) and isinstance(sc.reference_y, Sinusoid):
        period = path_period(sc.reference.frequency, sc.reference_y.frequency)
    return Lissajous(out["x"], out["y"], period, real)
