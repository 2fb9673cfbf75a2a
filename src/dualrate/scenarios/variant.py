"""Scenario variants: the same scenario with some parameters changed.

:meth:`Scenario.variant <dualrate.scenarios.Scenario.variant>` is the one way to derive one;
the sweep's grid points, the reproduction's ``p x M`` study and ``H = M + 1`` runs, the
design assistant and the command-line overrides all go through it. Each key changes what
a scenario file's key would (:data:`VARIANT_KEYS`); the rules that tie keys together are
written here once:

* ``M`` also caps the links (Bernoulli or Gilbert-Elliott) at ``M`` losses in a row (the
  loader's default, :func:`loss_cap`); ``M = 0`` leaves them uncapped;
* the packet horizon ``H`` (``M`` when not given) is at most :data:`MAX_HORIZON`, what a
  control packet of the UDP protocol can carry;
* a change of ``eta`` or of the whole ``delay`` law moves ``tau_mode`` to the new law's
  mode (the loader's default);
* the longest round trip must stay below ``NT``, so that packets cannot be disordered.

>>> from dualrate.scenarios import load_scenario
>>> sc = load_scenario("paper")
>>> sc.variant(H=4).config.horizon, sc.variant(q=20, r=8).mismatch
(4, (20.0, 8.0))
>>> sc.variant(p=1.5)
Traceback (most recent call last):
...
ValueError: p: must be in [0, 1)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from dualrate.config import ControllerConfig, Timing
from dualrate.estimation import EstimatorConfig
from dualrate.network.delay.base import DelayLaw
from dualrate.network.loss import Bernoulli, GilbertElliott
from dualrate.network.loss.base import LossModel
from dualrate.network.model import NetworkModel
from dualrate.scenarios.keys import VARIANT_KEYS
from dualrate.sensing import Sensor

if TYPE_CHECKING:
    from dualrate.scenarios.scenario import Scenario

_DELAY_ATTRIBUTES = {"eta": "eta", "phi": "phi", "tau_max": "max"}

MAX_ACTIONS = 64
"""Actions a control packet of the UDP protocol carries at most
(``dualrate.runtime.protocol.MAX_ACTIONS``: the runtime imports the scenarios, so they cannot
import it; a test checks that the two agree)."""

MAX_HORIZON = MAX_ACTIONS - 1
"""The longest packet horizon ``H``: a control packet carries ``H + 1`` actions."""


def loss_cap(M: int) -> int | None:
    """The links' cap on consecutive losses when the scenario gives none: ``M``, the design's
    bound, for ``M >= 1``; no cap (``None``) for ``M = 0``, which designs for no loss and must
    not make a lossy network lossless (docs/design.md, "M and the links' loss cap").

    >>> loss_cap(3), loss_cap(0)
    (3, None)
    """
    return M if M >= 1 else None


def horizon_reason(H: int, defaulted: bool) -> str | None:
    """Why a packet horizon ``H`` cannot be carried (``None`` when it can); ``defaulted``: ``H``
    is ``M``'s default.

    >>> horizon_reason(63, False) is None
    True
    >>> horizon_reason(64, True)  # doctest: +NORMALIZE_WHITESPACE
    'H = 64 (H defaults to M) needs 65 actions per control packet;
     the protocol carries at most 64 (H <= 63)'
    """
    if H <= MAX_HORIZON:
        return None
    what = f"H = {H} (H defaults to M)" if defaulted else f"H = {H}"
    return (
        f"{what} needs {H + 1} actions per control packet; the protocol carries at most "
        f"{MAX_ACTIONS} (H <= {MAX_HORIZON})"
    )


def _error(key: str, exc: ValueError) -> ValueError:
    """A constructor's ``ValueError("field: reason")`` as the error of the variant's ``key``."""
    return ValueError(f"{key}: {str(exc).partition(': ')[2] or exc}")


def derive(sc: Scenario, changes: Mapping[str, Any]) -> Scenario:
    """``sc`` with ``changes`` applied (see :meth:`Scenario.variant`)."""
    for key in changes:
        if key not in VARIANT_KEYS:
            raise ValueError(f"{key}: not a variant key; choose from {', '.join(VARIANT_KEYS)}")
    delay = _delay(sc.network.delay, changes)
    config = _config(sc, changes, delay)
    reason = horizon_reason(config.horizon, config.H is None)
    if reason is not None:
        raise ValueError(f"{'M' if config.H is None else 'H'}: {reason}")
    network = NetworkModel(
        _loss(sc.network.lr, "lr", changes), _loss(sc.network.rl, "rl", changes), delay
    )
    if delay.upper >= config.timing.NT:
        key = next((k for k in ("tau_max", "delay") if k in changes), "N")
        raise ValueError(
            f"{key}: the longest round trip ({delay.upper:g} s) must be below "
            f"NT = {config.timing.NT:g} s"
        )
    mismatch = tuple(float(changes.get(k, v)) for k, v in zip("qr", sc.mismatch, strict=True))
    for key, v in zip("qr", mismatch, strict=True):
        if not 0 <= v < 100:
            raise ValueError(f"{key}: must be in [0, 100) percent")
    sensor, estimator = _sensing(sc, changes)
    return dataclasses.replace(
        sc,
        config=config,
        network=network,
        mismatch=(mismatch[0], mismatch[1]),
        sensor=sensor,
        estimator=estimator,
    )


def _sensing(sc: Scenario, changes: Mapping[str, Any]) -> tuple[Sensor, EstimatorConfig | None]:
    kw = {k: changes[k] for k in ("measures", "quantum", "noise_std") if k in changes}
    try:
        sensor = dataclasses.replace(sc.sensor, **kw)
    except ValueError as exc:
        raise _error(next(iter(kw)), exc) from None
    estimator = sc.estimator
    if "estimator" in changes or "process_noise" in changes:
        base = estimator or EstimatorConfig()
        try:
            estimator = EstimatorConfig(
                changes.get("estimator", base.kind),
                process_noise=changes.get("process_noise", base.process_noise),
            )
        except ValueError as exc:
            raise _error("estimator" if "estimator" in changes else "process_noise", exc) from None
    if sensor.measures == "output" and estimator is None:
        raise ValueError("estimator: required when the sensor measures the output only")
    return sensor, estimator


def _delay(delay: DelayLaw, changes: Mapping[str, Any]) -> DelayLaw:
    if "delay" in changes:
        if not isinstance(changes["delay"], DelayLaw):
            raise ValueError("delay: must be a DelayLaw")
        delay = changes["delay"]
    for key, attr in _DELAY_ATTRIBUTES.items():
        if key in changes:
            if not hasattr(delay, attr):
                raise ValueError(f"{key}: the delay law {delay.name} has no {attr}")
            try:
                delay = dataclasses.replace(delay, **{attr: float(changes[key])})  # type: ignore[type-var]
            except ValueError as exc:
                raise _error(key, exc) from None
    return delay


def _config(sc: Scenario, changes: Mapping[str, Any], delay: DelayLaw) -> ControllerConfig:
    cfg = sc.config
    kw: dict[str, Any] = {}
    if "N" in changes:
        tm = cfg.timing
        try:
            kw["timing"] = Timing(T=tm.T, N=int(changes["N"]), t=tm.t)
        except ValueError as exc:
            raise _error("N", exc) from None
    if "M" in changes:
        kw["M"] = int(changes["M"])
    if "H" in changes:
        kw["H"] = None if changes["H"] is None else int(changes["H"])
    if "dd_wait" in changes:
        kw["dd_wait"] = None if changes["dd_wait"] is None else float(changes["dd_wait"])
    if "eta" in changes or "delay" in changes:
        kw["tau_mode"] = delay.mode
    try:
        return dataclasses.replace(cfg, **kw)
    except ValueError as exc:
        field, _, reason = str(exc).partition(": ")
        if field not in changes:  # e.g. a smaller N leaves dd_wait beyond NT
            field = "N" if "N" in changes else next(iter(changes))
        raise ValueError(f"{field}: {reason}") from None


def _loss(model: LossModel, link: str, changes: Mapping[str, Any]) -> LossModel:
    key = f"p_{link}"
    if link in changes:
        if not isinstance(changes[link], LossModel):
            raise ValueError(f"{link}: must be a LossModel")
        if key in changes or "p" in changes:
            raise ValueError(f"{key}: give the {link} loss model or its p, not both")
        return changes[link]
    named = next((k for k in (key, "p", "M") if k in changes), None)
    if named is None:
        return model
    if named == "M" and isinstance(model, GilbertElliott):  # the cap follows M, as Bernoulli's
        return dataclasses.replace(model, max_consecutive=loss_cap(int(changes["M"])))
    if not isinstance(model, Bernoulli):
        raise ValueError(f"{named}: the scenario's {link} loss model is not Bernoulli")
    p = float(changes.get(key, changes.get("p", model.p)))
    cap = loss_cap(int(changes["M"])) if "M" in changes else model.max_consecutive
    try:
        return Bernoulli(p, cap)
    except ValueError as exc:
        raise _error(named, exc) from None
