"""Write a scenario back to TOML: the variant's keys from its objects, the rest from its file.

A :class:`~dualrate.scenarios.Scenario` keeps objects (a delay law, loss models, a
controller configuration), not the text it was read from, and the plant keeps its
realisation, not the file's coefficients. So a scenario is written as its *base* document
(the parsed TOML it was derived from) with every key a variant can change
(:data:`~dualrate.scenarios.variant.VARIANT_KEYS`) and the metadata set from the objects;
the file is then loaded back and compared with the scenario, so that what is written is
what was meant.

>>> from dualrate.network.delay import ShiftedExponential
>>> delay_table(ShiftedExponential(0.04, 0.01, 0.08))
{'law': 'shifted-exponential', 'eta': 0.04, 'phi': 0.01, 'max': 0.08}
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dualrate.network.delay import DelayLaw
from dualrate.network.loss import Bernoulli, GilbertElliott
from dualrate.network.loss.base import LossModel
from dualrate.scenarios.loader import DELAY_LAWS, load_scenario
from dualrate.scenarios.scenario import Scenario
from dualrate.scenarios.toml_writer import dumps

_COMPARED = (
    "name",
    "description",
    "duration",
    "seed",
    "config",
    "network",
    "mismatch",
    "reference",
    "reference_y",
    "choices",
    "plant_io",
)


def delay_table(law: DelayLaw) -> dict[str, Any]:
    """The ``[network.delay]`` table of a delay law (no ``max`` when it is infinite)."""
    cls, keys = DELAY_LAWS.get(law.name, (None, {}))
    if cls is not type(law):
        raise ValueError(f"delay: a scenario file cannot hold the law {law.name}")
    table: dict[str, Any] = {"law": law.name}
    for key in keys:
        v = getattr(law, key)
        if not (key == "max" and math.isinf(v)):
            table[key] = v
    return table


def loss_table(model: LossModel) -> dict[str, Any]:
    """The ``[network.lr]`` or ``[network.rl]`` table of a capped Bernoulli or
    Gilbert-Elliott loss model."""
    if isinstance(model, Bernoulli) and model.max_consecutive is not None:
        return {"p": model.p, "max_consecutive": model.max_consecutive}
    if isinstance(model, GilbertElliott) and model.max_consecutive is not None:
        ge = {"p": model.p, "r": model.r, "h": model.h, "k": model.k}
        return {"model": "gilbert-elliott", **ge, "max_consecutive": model.max_consecutive}
    raise ValueError("losses: a scenario file holds capped Bernoulli or Gilbert-Elliott losses")


def scenario_document(sc: Scenario, base: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` (a parsed scenario file) with the metadata and variant keys of ``sc``.

    Keys that equal the loader's default are left out, so the file keeps following it:
    ``H`` (``M``), ``tau_mode`` (the law's mode), ``dd_wait`` (``T - t``); a mismatch table
    is written when ``base`` has one or the mismatch is not zero.
    """
    doc = _copy(base)
    cfg, tm = sc.config, sc.config.timing
    doc.update(name=sc.name, description=sc.description, duration=sc.duration, seed=sc.seed)
    doc["timing"] = {**doc.get("timing", {}), "T": tm.T, "N": tm.N, "t": tm.t}
    ctl = doc.setdefault("controller", {})
    ctl["M"] = cfg.M
    for key, value, default in (
        ("H", cfg.H, None),
        ("tau_mode", cfg.tau_mode, sc.network.delay.mode),
        ("dd_wait", cfg.dd_wait, None),
    ):
        if value == default:
            ctl.pop(key, None)
        else:
            ctl[key] = value
    net = doc.setdefault("network", {})
    net["delay"] = delay_table(sc.network.delay)
    net["lr"], net["rl"] = loss_table(sc.network.lr), loss_table(sc.network.rl)
    plant = doc.setdefault("plant", {})
    if "mismatch" in plant or sc.mismatch != (0.0, 0.0):
        plant["mismatch"] = {"q": sc.mismatch[0], "r": sc.mismatch[1]}
    doc.pop("choices", None)
    if sc.choices:
        doc["choices"] = dict(sc.choices)
    return doc


def write_scenario(
    path: str | Path, sc: Scenario, base: Mapping[str, Any], header: str = ""
) -> Scenario:
    """Write ``sc`` (derived from the document ``base``) as TOML and return it loaded back.

    ``header`` lines become ``#`` comments at the top.

    Raises
    ------
    ValueError
        The written file does not load back as ``sc`` (``base`` is not the document ``sc``
        was derived from), naming the first field that differs.
    """
    Path(path).write_text(dumps(scenario_document(sc, base), header))
    back = load_scenario(path)
    for name in _COMPARED:
        if getattr(back, name) != getattr(sc, name):
            raise ValueError(f"{name}: the written file {path} does not load back as the scenario")
    return back


def _copy(d: Any) -> Any:
    if isinstance(d, Mapping):
        return {k: _copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_copy(v) for v in d]
    return d
