"""Summary of a set of responses: the paper's indexes plus IAE, overshoot and settling time.

E and O are taken against ``nominal``; J1 and J2 against ``dd-np`` (the paper's worst case).
``settling_s`` is never a number that could be wrong: where it cannot be defined it is
``None`` and ``settling_note`` says why.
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
    settling_after_last_change,
    settling_time,
)
from dualrate.references import FilteredSteps
from dualrate.simulate.result import SimulationResult


def summarise(
    results: Mapping[str, SimulationResult], reference: Any = None, *, paper_only: bool = False
) -> dict[str, dict[str, Any]]:
    """``{strategy: {E, O, J1, J2, IAE, overshoot_pct, settling_s}}``; with ``paper_only``,
    the paper's indexes ``{E, O, J1, J2}`` alone, the same numbers (the rest is about 5 %
    of a simulation's time).

    Indexes that need a missing comparison response (nominal, or DD-NP) are ``None``.
    ``settling_s`` (2 % band) is computed per step when ``reference`` is
    :class:`FilteredSteps` (the longest of its steps, each from its step instant:
    :func:`~dualrate.metrics.settling_time`); for any other reference, from the reference's
    last change, to its final value (:func:`~dualrate.metrics.settling_after_last_change`).
    Where it cannot be defined it is ``None`` and the row has a ``settling_note`` saying why.

    >>> import numpy as np
    >>> from dualrate.network.realisation import Realisation
    >>> t = np.arange(4.0)
    >>> res = SimulationResult("nominal", t, np.ones(4), np.array([0.0, 0.9, 1.0, 1.0]),
    ...                        np.zeros(4), (), Realisation.ideal(1), 1.0)
    >>> row = summarise({"nominal": res})["nominal"]
    >>> row["settling_s"], "settling_note" in row
    (2.0, False)
    >>> row = summarise({"nominal": res}, FilteredSteps((0.0,), (2.0,), 0.0))["nominal"]
    >>> row["settling_s"], row["settling_note"]
    (None, 'the run ends before the output settles within 2 % of the step at 0 s')
    """
    nom = results.get("nominal")
    E: dict[str, float] = {}
    O: dict[str, float] = {}
    if nom is not None:
        for name, res in results.items():
            E[name] = accumulated_error(res.y, nom.y)
            O[name] = overshoot_deviation(res.y, nom.y)
    out: dict[str, dict[str, Any]] = {}
    for name, res in results.items():
        J1 = J2 = None
        if "dd-np" in E and name in E:
            J1 = relative_index(E[name], E["dd-np"])
            J2 = relative_index(O[name], O["dd-np"])
        if paper_only:
            out[name] = {"E": E.get(name), "O": O.get(name), "J1": J1, "J2": J2}
            continue
        dt = float(res.t[1] - res.t[0]) if len(res.t) > 1 else 0.0
        if isinstance(reference, FilteredSteps):
            settle = settling_time(res.t, res.y, reference.times, reference.levels)
        else:
            settle = settling_after_last_change(res.t, res.y, res.r)
        row: dict[str, Any] = {
            "E": E.get(name),
            "O": O.get(name),
            "J1": J1,
            "J2": J2,
            "IAE": iae(res.y, res.r, dt),
            "overshoot_pct": overshoot_pct(res.y, res.r),
            "settling_s": settle.seconds,
        }
        if settle.seconds is None:
            row["settling_note"] = settle.note
        out[name] = row
    return out
