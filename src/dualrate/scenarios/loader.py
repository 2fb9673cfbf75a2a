"""TOML scenario loader with strict keys and field-named errors.

Defaults that tie keys together are the variants' rules (:mod:`dualrate.scenarios.variant`):
a link's ``max_consecutive`` defaults to :func:`~dualrate.scenarios.variant.loss_cap` of
``controller.M`` (``M``, or no cap when ``M = 0``), and the packet horizon ``H`` (``M`` when
absent) must fit in a control packet of the protocol.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from dualrate.config import ControllerConfig, Timing
from dualrate.controllers.schedule import ConstantSchedule, GainSchedule, LinearSchedule
from dualrate.errors import InputError, read_text
from dualrate.estimation import EstimatorConfig
from dualrate.network.delay import Constant, DelayLaw, ShiftedExponential, ShiftedGamma, Uniform
from dualrate.network.loss import Bernoulli, GilbertElliott, LossModel
from dualrate.network.model import NetworkModel
from dualrate.plant import Plant
from dualrate.references import FilteredSteps, Sinusoid
from dualrate.scenarios.plant_io import PlantIOConfig
from dualrate.scenarios.scenario import Reference, Scenario
from dualrate.scenarios.section import Section
from dualrate.scenarios.variant import horizon_reason, loss_cap
from dualrate.sensing import Sensor


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    files = resources.files("dualrate.scenarios")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


_NONNEG = {"nonneg": True, "required": True}
_POSITIVE = {"positive": True, "required": True}
_MAX = {"default": math.inf, "positive": True}

DELAY_LAWS: dict[str, tuple[type[DelayLaw], dict[str, dict[str, Any]]]] = {
    "shifted-exponential": (ShiftedExponential, {"eta": _NONNEG, "phi": _POSITIVE, "max": _MAX}),
    "shifted-gamma": (
        ShiftedGamma,
        {"eta": _NONNEG, "shape": _POSITIVE, "scale": _POSITIVE, "max": _MAX},
    ),
    "uniform": (Uniform, {"low": _NONNEG, "high": _NONNEG}),
    "constant": (Constant, {"value": _NONNEG}),
}
"""``[network.delay]`` laws: ``law`` name -> (class, its keys with their checks). The keys
are the class's fields, in order; ``max`` defaults to no truncation."""


def _delay(sec: Section) -> DelayLaw:
    law = sec.string("law", choices=tuple(DELAY_LAWS))
    cls, keys = DELAY_LAWS[law]
    values = [sec.num(key, **checks) for key, checks in keys.items()]
    with sec.fields():
        return cls(*values)


def _reference(sec: Section) -> Reference:
    kind = sec.string("kind", choices=("filtered-steps", "sinusoid"))
    with sec.fields():
        if kind == "filtered-steps":
            return FilteredSteps(
                tuple(sec.numbers("times")),
                tuple(sec.numbers("levels")),
                sec.num("filter_tau", nonneg=True, required=True),
                sec.integer("order", 2, minimum=1),
            )
        return Sinusoid(
            sec.num("amplitude", required=True),
            sec.num("frequency", positive=True, required=True),
            sec.num("phase", 0.0),
            sec.num("offset", 0.0),
            sec.num("ramp", 0.0, nonneg=True),
        )


def parse(file: str, data: dict[str, Any]) -> Scenario:
    """The scenario of a parsed TOML document; ``file`` names it in errors."""
    top = Section(file, "", data)
    name = top.string("name")
    description = top.string("description", "")
    duration = top.num("duration", 40.0, positive=True)
    seed = top.integer("seed", 1)

    ps = top.section("plant")
    num, den = ps.numbers("num"), ps.numbers("den")
    sat = ps.opt_num("saturation", positive=True)
    dz = ps.opt_num("dead_zone", nonneg=True)
    dzm = ps.string("dead_zone_model", "shift", ("shift", "cut"))
    comp = ps.boolean("dead_zone_compensation", False)
    mm = ps.optional_section("mismatch")
    q = r = 0.0
    if mm is not None:
        q, r = mm.num("q", 0.0, nonneg=True), mm.num("r", 0.0, nonneg=True)
        if q >= 100:
            raise mm.error("q", "must be below 100 percent")
        if r >= 100:
            raise mm.error("r", "must be below 100 percent")
        mm.done()
    ps.done()
    try:
        model = Plant.from_tf(
            num,
            den,
            saturation=sat,
            dead_zone=dz,
            dead_zone_model=dzm,  # type: ignore[arg-type]
            compensation=comp,
        )
    except (ValueError, ZeroDivisionError) as exc:
        raise ps.error("den", str(exc)) from None

    ts = top.section("timing")
    T, N, t = (
        ts.num("T", positive=True, required=True),
        ts.integer("N", minimum=1),
        ts.num("t", positive=True, required=True),
    )
    with ts.fields():
        timing = Timing(T=T, N=N, t=t)
    ts.done()

    ns = top.section("network")
    ds = ns.section("delay")
    delay = _delay(ds)
    ds.done()

    cs = top.section("controller")
    M = cs.integer("M", minimum=0)
    H = cs.opt_integer("H", minimum=0)
    sch = cs.optional_section("schedule")
    schedule: GainSchedule = LinearSchedule()
    if sch is not None:
        law = sch.string("law", "linear", ("linear", "none"))
        if law == "linear":
            schedule = LinearSchedule(sch.num("kp_per_s", -50.0), sch.num("td_per_s", 0.5))
        else:
            schedule = ConstantSchedule()
        sch.done()
    tau_mode = cs.opt_num("tau_mode", nonneg=True)
    with cs.fields():
        config = ControllerConfig(
            timing,
            Kp=cs.num("Kp", required=True),
            Td=cs.num("Td", nonneg=True, required=True),
            Ti=cs.num("Ti", positive=True, required=True),
            M=M,
            H=H,
            schedule=schedule,
            tau_mode=delay.mode if tau_mode is None else tau_mode,
            dd_wait=cs.opt_num("dd_wait", nonneg=True),
            fallback=cs.string("fallback", "hold", ("hold", "zero", "ramp")),  # type: ignore[arg-type]
            ramp_time=cs.num("ramp_time", 0.5, positive=True),
            lr_loss_without_prediction=cs.string(  # type: ignore[arg-type]
                "lr_loss_without_prediction", "hold-measurement", ("hold-measurement", "skip")
            ),
            predict_nonlinearities=cs.boolean("predict_nonlinearities", True),
        )
    cs.done()
    too_long = horizon_reason(config.horizon, H is None)
    if too_long is not None:
        raise cs.error("M" if H is None else "H", too_long)
    if delay.upper >= timing.NT:
        raise ds.error(
            "max" if delay.name.startswith("shifted") else "law",
            f"the longest round trip ({delay.upper:g} s) must be below NT = {timing.NT:g} s, "
            "or packets could be disordered",
        )

    def loss(key: str) -> LossModel:
        s = ns.section(key)
        model = s.string("model", "bernoulli", LOSS_MODELS)
        if model == "gilbert-elliott":
            return _gilbert_elliott(s, M)
        p = s.num("p", 0.0, nonneg=True)
        if p >= 1:
            raise s.error("p", "must be below 1")
        cap = s.opt_integer("max_consecutive", minimum=0)
        s.done()
        return Bernoulli(p, loss_cap(M) if cap is None else cap)

    network = NetworkModel(loss("lr"), loss("rl"), delay)
    ns.done()

    rs = top.section("reference")
    reference = _reference(rs)
    rs.done()
    reference_y: Reference | None = None
    rys = top.optional_section("reference_y")
    if rys is not None:
        reference_y = _reference(rys)
        rys.done()
    axes_network = "independent"
    axs = top.optional_section("axes")
    if axs is not None:
        if reference_y is None:
            raise axs.error("network", "needs a [reference_y] table (a second axis)")
        axes_network = axs.string("network", "independent", ("independent", "shared"))
        axs.done()

    sensor, estimator = _sensing(top, file)
    if sensor.measures == "output" and estimator is not None:
        try:  # an estimator the plant's model cannot support is refused here, not mid-run
            estimator.build(model, timing, sensor)
        except ValueError as exc:
            raise InputError(file, "estimator", str(exc).partition(": ")[2] or str(exc)) from None

    plant_io = _plant_io(top)
    choices: dict[str, str] = {}
    ch = top.optional_section("choices")
    if ch is not None:
        for key in list(ch.data):
            choices[key] = ch.string(key)
    top.done()
    return Scenario(
        name,
        description,
        file,
        duration,
        seed,
        config,
        model,
        (q, r),
        network,
        reference,
        choices,
        reference_y,
        sensor,
        estimator,
        plant_io,
        axes_network=axes_network,
    )


def _sensing(top: Section, file: str) -> tuple[Sensor, EstimatorConfig | None]:
    """The optional ``[sensor]`` and ``[estimator]`` tables."""
    sensor = Sensor()
    ss = top.optional_section("sensor")
    if ss is not None:
        with ss.fields():
            sensor = Sensor(
                ss.string("measures", "state", ("state", "output")),  # type: ignore[arg-type]
                quantum=ss.num("quantum", 0.0, nonneg=True),
                noise_std=ss.num("noise_std", 0.0, nonneg=True),
            )
        ss.done()
    estimator: EstimatorConfig | None = None
    es = top.optional_section("estimator")
    if es is not None:
        with es.fields():
            estimator = EstimatorConfig(
                es.string("kind", "kalman", ("kalman", "difference")),  # type: ignore[arg-type]
                process_noise=es.num("process_noise", 0.05, nonneg=True),
            )
        es.done()
    if sensor.measures == "output" and estimator is None:
        raise InputError(file, "estimator", 'required when sensor.measures = "output"')
    return sensor, estimator


def _plant_io(top: Section) -> PlantIOConfig:
    """The optional ``[plant_io]`` table (default: the simulated plant)."""
    s = top.optional_section("plant_io")
    if s is None:
        return PlantIOConfig()

    def text(key: str) -> str | None:
        return s.string(key) if key in s.data else None

    kind = s.string("kind", "sim", ("sim", "opcua", "python"))
    url, target = text("url"), text("target")
    if url is not None and not url.startswith("opc.tcp://"):
        raise s.error("url", "must be opc.tcp://HOST:PORT")
    if target is not None and not is_target(target):
        raise s.error("target", "must be MODULE:CLASS")
    if kind == "python" and target is None:
        raise s.error("target", 'required when kind = "python"')
    with s.fields():
        config = PlantIOConfig(
            kind,  # type: ignore[arg-type]
            url=url,
            y_node=s.string("y_node", PlantIOConfig.y_node),
            u_node=s.string("u_node", PlantIOConfig.u_node),
            x_node=s.string("x_node", PlantIOConfig.x_node),
            target=target,
            fail_safe=s.string("fail_safe", "hold", ("hold", "zero")),  # type: ignore[arg-type]
            timeout=s.opt_num("timeout", positive=True),
            certificate=text("certificate"),
            private_key=text("private_key"),
        )
    s.done()
    return config


def is_target(target: str) -> bool:
    """Whether ``target`` is ``MODULE:CLASS``: a dotted module name and a class name.

    >>> is_target("rig.daq:Driver"), is_target("rig.daq"), is_target("a b:C")
    (True, False, False)
    """
    module, sep, cls = target.partition(":")
    return bool(sep) and cls.isidentifier() and all(p.isidentifier() for p in module.split("."))


def read_document(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """The parsed TOML of a built-in scenario (by name) or of a file, and the file's name.

    A file is read as UTF-8 (a byte-order mark allowed).

    Raises
    ------
    InputError
        Missing file (the message lists the built-in names), a file that is not UTF-8, or
        bad TOML.
    """
    s = str(name_or_path)
    names = builtin_names()
    if s in names and not Path(s).exists():
        res = resources.files("dualrate.scenarios") / f"{s}.toml"
        text, file = res.read_text(encoding="utf-8"), f"{s}.toml"
    elif not Path(s).exists():
        raise InputError(
            s, "file", f"no such file, nor a built-in scenario (built-in: {', '.join(names)})"
        )
    else:
        file = s
        text = read_text(s)  # UTF-8, a byte-order mark dropped
    try:
        return tomllib.loads(text), file
    except tomllib.TOMLDecodeError as exc:
        raise InputError(file, "toml", str(exc)) from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path.

    Raises
    ------
    InputError
        Missing file, bad TOML, a bad value or an unknown key (the message names the field).
    """
    doc, file = read_document(name_or_path)
    return parse(file, doc)


LOSS_MODELS = ("bernoulli", "gilbert-elliott")
"""The ``model`` of a ``[network.lr]`` or ``[network.rl]`` table."""


def _gilbert_elliott(s: Section, M: int) -> GilbertElliott:
    """A ``model = "gilbert-elliott"`` link: netem's ``gemodel`` probabilities ``p`` (good to
    bad), ``r`` (bad to good), ``h`` (kept in the bad state, default 0) and ``k`` (kept in
    the good state, default 1) as fractions, capped at ``max_consecutive`` (default: as a
    Bernoulli link's)."""
    values = {name: s.num(name, default) for name, default in (("p", None), ("r", None))}
    values.update({name: s.num(name, default) for name, default in (("h", 0.0), ("k", 1.0))})
    cap = s.opt_integer("max_consecutive", minimum=0)
    s.done()
    try:
        return GilbertElliott(**values, max_consecutive=loss_cap(M) if cap is None else cap)
    except ValueError as exc:
        field, _, reason = str(exc).partition(": ")
        raise s.error(field, reason) from None
