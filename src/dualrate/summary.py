"""Summary of a set of responses: the paper's indexes plus IAE, overshoot and settling time.

E and O are taken against ``nominal``; J1 and J2 against ``dd-np`` (the paper's worst case).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dualrate.metrics import (
    accumulated_error,
    iae,
    overshoot_deviation,
    overshoot_pct,
    relative_index,
    settling_time,
)
from dualrate.references import FilteredSteps
from dualrate.simulate.result import SimulationResult


def summarise(
    results: Mapping[str, SimulationResult], reference: Any = None
) -> dict[str, dict[str, float | None]]:
    """``{strategy: {E, O, J1, J2, IAE, overshoot_pct, settling_s}}``.

    Indexes that need a missing comparison response (nominal, or DD-NP) are ``None``.
    ``settling_s`` is computed per step when ``reference`` is :class:`FilteredSteps`
    (the longest of its steps), else against the final reference value from ``t = 0``.
    """
    nom = results.get("nominal")
    E: dict[str, float] = {}
    O: dict[str, float] = {}
    if nom is not None:
        for name, res in results.items():
            E[name] = accumulated_error(res.y, nom.y)
            O[name] = overshoot_deviation(res.y, nom.y)
    out: dict[str, dict[str, float | None]] = {}
    for name, res in results.items():
        dt = float(res.t[1] - res.t[0]) if len(res.t) > 1 else 0.0
        if isinstance(reference, FilteredSteps):
            settle = settling_time(res.t, res.y, reference.times, reference.levels)
        else:
            settle = settling_time(res.t, res.y, [0.0], [float(res.r[-1])])
        J1 = J2 = None
        if "dd-np" in E and name in E:
            J1 = relative_index(E[name], E["dd-np"])
            J2 = relative_index(O[name], O["dd-np"])
        out[name] = {
            "E": E.get(name),
            "O": O.get(name),
            "J1": J1,
            "J2": J2,
            "IAE": iae(res.y, res.r, dt),
            "overshoot_pct": overshoot_pct(res.y, res.r),
            "settling_s": settle,
        }
    return out
