"""Which plant the local side drives: the scenario's ``[plant_io]``, overridden by the command line.

``dualrate local --plant-io sim|opcua|python:MODULE:CLASS`` picks the driver:

- ``sim``: :class:`~dualrate.runtime.plant_io.SimulatedPlant` of the scenario's plant
  (the default);
- ``opcua``: ``dualrate.runtime.opcua.client.OpcUaPlant`` at ``--opcua-url``;
- ``python:MODULE:CLASS``: a user's class, imported from ``MODULE`` (the current directory
  first on ``sys.path``, as ``python -m`` has it) and built as ``CLASS(scenario)``: it gets
  the :class:`~dualrate.scenarios.Scenario` and must have ``read(now)`` and
  ``write(u, now)`` (:class:`~dualrate.runtime.plant_io.PlantIO`), and may have ``open()``
  and ``close()``.

:func:`guarded_plant` then puts the driver behind a
:class:`~dualrate.runtime.plant_guard.GuardedPlant` with the deadline and the fail-safe
action. Every mistake is an :class:`~dualrate.errors.InputError` naming the option.

>>> cfg = plant_config(PlantIOConfig(), plant_io="python:rig:Driver", fail_safe="zero")
>>> cfg.kind, cfg.target, cfg.fail_safe
('python', 'rig:Driver', 'zero')
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dualrate.errors import InputError
from dualrate.runtime.plant_guard import GuardedPlant, direct
from dualrate.runtime.plant_io import PlantIO, PlantIOError, SimulatedPlant
from dualrate.runtime.plant_worker import WorkerThread
from dualrate.scenarios.loader import is_target
from dualrate.scenarios.plant_io import PlantIOConfig, node_ids

if TYPE_CHECKING:
    from dualrate.scenarios import Scenario

OPTION = "--plant-io"


def plant_config(
    config: PlantIOConfig,
    *,
    plant_io: str | None = None,
    url: str | None = None,
    certificate: str | None = None,
    private_key: str | None = None,
    fail_safe: str | None = None,
    opcua_axis: str | None = None,
) -> PlantIOConfig:
    """``config`` (the scenario's ``[plant_io]``) with the command line's choices applied;
    ``opcua_axis`` names a twin's axis, whose node ids (:func:`node_ids`) replace the table's.

    >>> plant_config(PlantIOConfig(), plant_io="opcua", opcua_axis="y").u_node
    'ns=2;s=dualrate.y.u'
    """
    changes: dict[str, Any] = {}
    if plant_io is not None:
        kind, _, target = plant_io.partition(":")
        if kind not in ("sim", "opcua", "python") or (kind == "python") != bool(target):
            raise InputError(OPTION, "plant_io", "must be sim, opcua or python:MODULE:CLASS")
        changes.update(kind=kind, target=target or config.target)
        if kind == "python" and not is_target(target):
            raise InputError(OPTION, "plant_io", f"{target!r}: must be python:MODULE:CLASS")
    if url is not None:
        if not url.startswith("opc.tcp://"):
            raise InputError("--opcua-url", "url", "must be opc.tcp://HOST:PORT")
        changes["url"] = url
    if (certificate is None) != (private_key is None):
        raise InputError("--opcua-cert", "certificate", "give both --opcua-cert and --opcua-key")
    if certificate is not None:
        changes.update(certificate=certificate, private_key=private_key)
    if fail_safe is not None:
        changes["fail_safe"] = fail_safe
    if opcua_axis is not None:
        if not opcua_axis.isidentifier():
            raise InputError("--opcua-axis", "axis", f"{opcua_axis!r}: must be a name, e.g. x")
        changes.update(zip(("y_node", "u_node", "x_node"), node_ids(opcua_axis), strict=True))
    try:
        return dataclasses.replace(config, **changes)
    except ValueError as exc:
        key, _, reason = str(exc).partition(": ")
        raise InputError(OPTION, key, reason) from None


def load_driver(target: str, sc: Scenario) -> PlantIO:
    """Build ``CLASS(sc)`` of ``MODULE:CLASS``, the current directory first on ``sys.path``.

    Raises
    ------
    InputError
        The module or the class is missing, the class cannot be built, or the object has no
        ``read`` or ``write`` method.
    """
    name, _, cls_name = target.partition(":")
    where = f"python:{target}"
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(name)
    except ImportError as exc:
        raise InputError(OPTION, where, f"cannot import module {name!r} ({exc})") from None
    except Exception as exc:  # the user's module failed while it was imported
        raise InputError(OPTION, where, f"module {name!r} failed: {_what(exc)}") from None
    cls = getattr(module, cls_name, None)
    if not callable(cls):
        raise InputError(OPTION, where, f"module {name!r} has no class {cls_name!r}")
    try:
        driver = cls(sc)
    except Exception as exc:
        raise InputError(OPTION, where, f"{cls_name}(scenario) failed: {_what(exc)}") from None
    for method in ("read", "write"):
        if not callable(getattr(driver, method, None)):
            raise InputError(OPTION, where, f"{cls_name} has no method {method}(...)")
    return driver


def _what(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, PlantIOError) else f"{type(exc).__name__}: {exc}"


def build_driver(sc: Scenario, config: PlantIOConfig, timeout: float) -> PlantIO:
    """The driver ``config`` names (not opened yet)."""
    if config.kind == "sim":
        return SimulatedPlant(sc.plant())
    if config.kind == "python":
        return load_driver(config.target or "", sc)
    if config.url is None:
        raise InputError("--opcua-url", "url", "required with --plant-io opcua")
    try:
        from dualrate.runtime.opcua.client import OpcUaPlant
    except ImportError as exc:
        raise InputError(OPTION, "opcua", f"the OPC UA client is not available ({exc})") from None
    try:
        plant: PlantIO = OpcUaPlant(config, measures=sc.sensor.measures, timeout=timeout)
    except Exception as exc:
        raise InputError(OPTION, config.url, f"the OPC UA client failed: {_what(exc)}") from None
    return plant


def open_driver(driver: PlantIO, where: str) -> None:
    """Call the driver's ``open()`` if it has one; a failure is an :class:`InputError`."""
    open_ = getattr(driver, "open", None)
    if open_ is None:
        return
    try:
        open_()
    except Exception as exc:
        raise InputError(OPTION, where, f"cannot reach the plant: {_what(exc)}") from None


def deadline(sc: Scenario, config: PlantIOConfig, time_scale: float) -> float:
    """Wall seconds a read or write may take: ``timeout``, or the fast period T.

    A call that ends within T ends before the next fast instant, so it costs no actuation;
    a fault costs at least the period's measurement and the writes until a reconnection.

    >>> from dualrate.scenarios import load_scenario
    >>> deadline(load_scenario("experiment"), PlantIOConfig(), 0.5)
    0.05
    """
    if config.timeout is not None:
        return config.timeout
    return sc.config.timing.T * time_scale


def guarded_plant(
    sc: Scenario,
    config: PlantIOConfig,
    *,
    time_scale: float,
    mono: Callable[[], float],
    log: Callable[[str], None] | None = None,
) -> GuardedPlant:
    """The driver of ``config``, opened, behind its deadline and fail-safe action.

    A user's driver runs on a :class:`~dualrate.runtime.plant_worker.WorkerThread` (a call
    that hangs cannot hold the loop); the simulated plant and the OPC UA client (which keeps
    its own timeout) run on the loop's thread. The simulated plant has no deadline: it
    cannot fail, and a preemption of the process is not a fault of the plant.
    """
    limit = deadline(sc, config, time_scale)
    driver = build_driver(sc, config, limit)
    where = {"sim": "sim", "opcua": config.url or "", "python": f"python:{config.target}"}
    open_driver(driver, where[config.kind])
    return GuardedPlant(
        driver,
        deadline=math.inf if config.kind == "sim" else limit,
        fail_safe=config.fail_safe,
        mono=mono,
        log=log,
        runner=WorkerThread() if config.kind == "python" else direct,
        n_state=len(sc.model.ss.A),
    )
