"""The axes of a two-axis scenario (Figure 12): one scenario per axis, and their plant ids.

A scenario with a ``[reference_y]`` table has two axes, ``x`` and ``y``; the ``y`` axis is
the scenario with ``reference_y`` as its reference (the paper identifies only the X axis, so
both axes have the file's plant model). Over UDP each axis is a plant of its own at the one
remote: plant id 1 is the X axis, plant id 2 the Y axis (:data:`AXIS_PLANT_IDS`). The
``[axes]`` table says whether the two axes share one network (``network = "shared"``: the same
losses and delays, as one packet per period carrying both axes would see) or not
(``"independent"``, the default).

>>> from dualrate.scenarios import load_scenario
>>> sc = load_scenario("lissajous")
>>> axes_of(sc), axis_scenario(sc, "y").reference == sc.reference_y
(('x', 'y'), True)
>>> axes_of(load_scenario("paper"))
('x',)
"""

from __future__ import annotations

import dataclasses

from dualrate.errors import InputError
from dualrate.scenarios.scenario import Scenario

AXES = ("x", "y")
"""The axes a scenario can have, in order."""

AXIS_PLANT_IDS = {"x": 1, "y": 2}
"""The plant id of each axis at a remote that serves both (``remote --axes x,y``)."""

AXES_NETWORKS = ("independent", "shared")
"""The values of ``[axes] network``."""


def axes_of(sc: Scenario) -> tuple[str, ...]:
    """``("x", "y")`` when the scenario has a ``[reference_y]``, else ``("x",)``."""
    return AXES if sc.reference_y is not None else AXES[:1]


def axis_scenario(sc: Scenario, axis: str) -> Scenario:
    """The scenario of one axis: ``sc`` itself for ``x``, ``sc`` with ``reference_y`` as its
    reference for ``y``.

    Raises
    ------
    InputError
        ``axis`` is not one of :data:`AXES`, or it is ``y`` and the file has no
        ``[reference_y]``.
    """
    if axis not in AXES:
        raise InputError("--axis", "axis", f"must be one of {', '.join(AXES)}")
    if axis == "x":
        return sc
    if sc.reference_y is None:
        raise InputError(sc.source, "reference_y", "missing table (needed for the Y axis)")
    return dataclasses.replace(sc, reference=sc.reference_y)


def parse_axes(text: str, sc: Scenario) -> tuple[str, ...]:
    """The comma-separated axes of ``--axes`` (e.g. ``x,y``), each one the scenario has.

    >>> from dualrate.scenarios import load_scenario
    >>> parse_axes("x,y", load_scenario("lissajous"))
    ('x', 'y')
    """
    axes = tuple(a.strip() for a in text.split(",") if a.strip())
    if not axes or len(set(axes)) != len(axes):
        raise InputError("--axes", "axes", "must name each axis once, e.g. x,y")
    for a in axes:
        if a not in axes_of(sc):
            have = ",".join(axes_of(sc))
            raise InputError("--axes", "axes", f"{a!r}: the scenario's axes are {have}")
    return axes
