"""The batch engine agrees with the reference simulator on generated scenarios.

One builder, :func:`scenario_doc`, writes the tables of a scenario file (the sensor and the
estimator included: output sensing, quantisation and noise, whose draws come with the
realisations), and
:func:`make_case` loads it and adds what the loader cannot express (a dead zone in the plant
or in the model only, Gilbert-Elliott losses, traces with long loss runs and late packets, a
gain schedule that takes floats only). Every choice goes through a :class:`Chooser`:
hypothesis draws 60 examples, and a probe walks every value of every choice, one case per
value, so that the agreement is checked on each. The coverage tests fail when an option of
``ControllerConfig``, of the plant's actuator, of the network or of the scenario loader
exists that the generator does not draw, naming it.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import math
import tempfile
import typing
import zlib
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, Protocol, TypeVar

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import dualrate.network.delay as delay_laws
import dualrate.network.loss as loss_models
from dualrate.config import ControllerConfig, Timing
from dualrate.network.loss import Bernoulli, GilbertElliott, LossModel
from dualrate.network.model import NetworkModel
from dualrate.network.realisation import Realisation
from dualrate.plant import Actuation
from dualrate.scenarios import builtin_names, load_scenario
from dualrate.scenarios.section import Section
from dualrate.sensing import sensor_noise
from dualrate.simulate import simulate
from dualrate.simulate.batch import BatchRealisation, realise_batch, simulate_batch
from dualrate.strategies import STRATEGIES
from dualrate.summary import summarise
from dualrate.system import System

V = TypeVar("V")
TOL = 1e-9  # of the responses' size, for y, u, E and O; J1 and J2 through their conditioning
PLANTS = (([6.3], [1.0, 17.7, 0.0]), ([2.0], [1.0, 3.0]), ([40.0], [1.0, 12.0, 30.0, 0.0]))


class Chooser(Protocol):
    """Makes the generator's choices: a value from options, a number in a range."""

    def pick(self, name: str, options: Sequence[V]) -> V: ...

    def num(self, name: str, lo: float, hi: float) -> float: ...

    def integer(self, name: str, lo: int, hi: int) -> int: ...


# --------------------------------------------------------------------------- the generator


def _maybe(c: Chooser, name: str) -> bool:
    return c.pick(f"{name} given", (False, True))


def _set(c: Chooser, tab: dict[str, Any], key: str, name: str, options: Sequence[Any]) -> None:
    """``tab[key]`` one of ``options``, or left out (the loader's default)."""
    v = c.pick(name, (None, *options))
    if v is not None:
        tab[key] = v


def _reference(c: Chooser, name: str, duration: float) -> dict[str, Any]:
    if c.pick(f"{name}.kind", ("filtered-steps", "sinusoid")) == "filtered-steps":
        n = c.integer(f"{name}.steps", 1, 3)
        times = [0.0] + [round(duration * i / (n + 1), 6) for i in range(1, n)]
        levels = [c.num(f"{name}.level{i}", -0.1, 0.1) for i in range(n)]
        tab: dict[str, Any] = {"kind": "filtered-steps", "times": times, "levels": levels}
        tab["filter_tau"] = 0.0
        if _maybe(c, f"{name}.filter_tau"):
            tab["filter_tau"] = c.num(f"{name}.filter_tau", 0.01, 0.3)
        _set(c, tab, "order", f"{name}.order", (1, 2))
        return tab
    tab = {"kind": "sinusoid", "amplitude": c.num(f"{name}.amplitude", -0.1, 0.1)}
    tab["frequency"] = c.num(f"{name}.frequency", 0.2, 3.0)
    for key, lo, hi in (("phase", -3.0, 3.0), ("offset", -0.05, 0.05), ("ramp", 0.05, 1.0)):
        if _maybe(c, f"{name}.{key}"):
            tab[key] = c.num(f"{name}.{key}", lo, hi)
    return tab


def _delay(c: Chooser, T: float, NT: float, t: float) -> dict[str, Any]:
    reach = c.pick("delay.reach", ("within T", "near NT") + (("beyond T",) if NT > T else ()))
    # "near NT": some delays round to NT itself and arrive after their period (late).
    f = c.num("delay.upper", 0.3, 0.9)
    upper = {"within T": f * T, "beyond T": T + f * (NT - T), "near NT": NT - 0.3 * t}[reach]
    law = c.pick("delay.law", ("shifted-exponential", "shifted-gamma", "uniform", "constant"))
    eta = upper * c.num("delay.eta", 0.0, 0.5)
    if law == "shifted-exponential":
        return {"law": law, "eta": eta, "phi": upper * c.num("delay.phi", 0.1, 1.0), "max": upper}
    if law == "shifted-gamma":
        shape, scale = c.num("delay.shape", 0.5, 3.0), upper * c.num("delay.scale", 0.05, 0.5)
        return {"law": law, "eta": eta, "shape": shape, "scale": scale, "max": upper}
    if law == "uniform":
        return {"law": law, "low": eta, "high": upper}
    return {"law": law, "value": upper * c.num("delay.value", 0.5, 1.0)}


def _controller(c: Chooser, T: float, NT: float, t: float) -> dict[str, Any]:
    M = c.integer("controller.M", 0, 5)
    tab: dict[str, Any] = {"M": M, "Kp": c.num("controller.Kp", 2.0, 15.0)}
    tab["Td"] = c.num("controller.Td", 0.0, 0.05)
    tab["Ti"] = c.num("controller.Ti", 0.5, 5.0)
    relation = c.pick("controller.H", ("default", "H = M", "H > M") + (("H < M",) if M else ()))
    if relation == "H = M":
        tab["H"] = M
    elif relation == "H > M":
        tab["H"] = M + 1 + c.integer("controller.H - M", 0, 2)
    elif relation == "H < M":
        tab["H"] = c.integer("controller.H below M", 0, M - 1)
    schedule = c.pick("controller.schedule", ("default", "linear", "linear defaults", "none"))
    if schedule == "linear":
        tab["schedule"] = {"law": "linear", "kp_per_s": c.num("schedule.kp_per_s", -80.0, 0.0)}
        tab["schedule"]["td_per_s"] = c.num("schedule.td_per_s", 0.0, 1.0)
    elif schedule != "default":
        tab["schedule"] = {} if schedule == "linear defaults" else {"law": "none"}
    if _maybe(c, "controller.tau_mode"):
        tab["tau_mode"] = NT * c.num("controller.tau_mode", 0.0, 1.2)
    waits = ("default", "zero", "inside", "near NT") + (("at T",) if NT > T else ())
    wait = c.pick("controller.dd_wait", waits)
    if wait != "default":
        inside = NT * c.num("controller.dd_wait", 0.0, 0.99)
        # "near NT" rounds to NT: the DD actuator then has no timeout in the period.
        tab["dd_wait"] = {"zero": 0.0, "inside": inside, "at T": T, "near NT": NT - 0.4 * t}[wait]
    _set(c, tab, "fallback", "controller.fallback", ("hold", "zero", "ramp"))
    if _maybe(c, "controller.ramp_time"):
        tab["ramp_time"] = NT * c.num("controller.ramp_time", 0.5, 8.0)
    key = "lr_loss_without_prediction"
    _set(c, tab, key, f"controller.{key}", ("hold-measurement", "skip"))
    _set(c, tab, "predict_nonlinearities", "controller.predict_nonlinearities", (True, False))
    return tab


def _sensing(c: Chooser, doc: dict[str, Any]) -> None:
    """The ``[sensor]`` and ``[estimator]`` tables (the estimator is required with output
    sensing, optional otherwise); a quantum and a noise of zero or not."""
    if _maybe(c, "sensor"):
        tab: dict[str, Any] = {}
        _set(c, tab, "measures", "sensor.measures", ("state", "output"))
        for key, lo, hi in (("quantum", 1e-5, 1e-3), ("noise_std", 1e-5, 1e-3)):
            size = c.pick(f"sensor.{key} size", ("default", "zero", "positive"))
            if size != "default":
                tab[key] = 0.0 if size == "zero" else c.num(f"sensor.{key}", lo, hi)
        doc["sensor"] = tab
    output = doc.get("sensor", {}).get("measures") == "output"
    if output or _maybe(c, "estimator"):
        est: dict[str, Any] = {}
        _set(c, est, "kind", "estimator.kind", ("kalman", "difference"))
        name = "estimator.process_noise"
        size = c.pick(f"{name} size", ("default", "zero", "positive"))
        if size != "default":
            est["process_noise"] = 0.0 if size == "zero" else c.num(name, 0.005, 0.5)
        doc["estimator"] = est


def scenario_doc(c: Chooser) -> dict[str, Any]:
    """The tables of a scenario file: every key the scenario loader reads."""
    t = c.pick("timing.t", (0.001, 0.002, 0.005))
    L, N = c.pick("timing.L", (1, 2, 3, 5, 10, 20, 100)), c.pick("timing.N", (1, 2, 3, 4))
    T = L * t
    NT = N * T
    periods = c.integer("periods", 2, 40)
    partial = c.pick("last period", ("whole", "partial")) == "partial"
    duration = round((periods - 0.4 * partial) * NT, 9)
    num, den = PLANTS[c.integer("plant", 0, len(PLANTS) - 1)]
    plant: dict[str, Any] = {"num": num, "den": den}
    if _maybe(c, "plant.saturation"):
        plant["saturation"] = c.num("plant.saturation", 0.05, 1.5)
    if _maybe(c, "plant.dead_zone"):
        plant["dead_zone"] = c.num("plant.dead_zone", 0.0, 0.1)
    _set(c, plant, "dead_zone_model", "plant.dead_zone_model", ("shift", "cut"))
    _set(c, plant, "dead_zone_compensation", "plant.dead_zone_compensation", (False, True))
    if _maybe(c, "plant.mismatch"):
        plant["mismatch"] = {}
        for key in ("q", "r"):
            if _maybe(c, f"mismatch.{key}"):
                plant["mismatch"][key] = c.num(f"mismatch.{key}", 0.0, 40.0)
    network: dict[str, Any] = {"delay": _delay(c, T, NT, t)}
    for link in ("lr", "rl"):
        tab = network[link] = {}
        _set(c, tab, "model", f"network.{link}.model", ("bernoulli", "gilbert-elliott"))
        if tab.get("model") == "gilbert-elliott":
            tab["p"] = c.num(f"network.{link}.ge.p", 0.0, 0.5)
            tab["r"] = c.num(f"network.{link}.ge.r", 0.1, 1.0)
            if _maybe(c, f"network.{link}.ge.h"):
                tab["h"] = c.num(f"network.{link}.ge.h", 0.0, 1.0)
            if _maybe(c, f"network.{link}.ge.k"):
                tab["k"] = c.num(f"network.{link}.ge.k", 0.5, 1.0)
        elif _maybe(c, f"network.{link}.p"):
            tab["p"] = c.num(f"network.{link}.p", 0.0, 0.8)
        if _maybe(c, f"network.{link}.max_consecutive"):
            tab["max_consecutive"] = c.integer(f"network.{link}.cap", 0, 8)
    doc: dict[str, Any] = {"name": "generated", "duration": duration}
    if _maybe(c, "description"):
        doc["description"] = "a generated scenario"
    if _maybe(c, "seed"):
        doc["seed"] = c.integer("seed", 0, 10_000)
    doc.update(plant=plant, timing={"T": T, "N": N, "t": t}, network=network)
    doc["controller"] = _controller(c, T, NT, t)
    doc["reference"] = _reference(c, "reference", duration)
    if _maybe(c, "reference_y"):
        doc["reference_y"] = _reference(c, "reference_y", duration)
        if _maybe(c, "axes"):
            doc["axes"] = {}
            _set(c, doc["axes"], "network", "axes network", ("independent", "shared"))
    _sensing(c, doc)
    if _maybe(c, "plant_io"):  # how the local reaches the plant: no simulation reads it
        doc["plant_io"] = {
            "kind": c.pick("plant_io.kind", ("sim", "opcua", "python")),
            "url": "opc.tcp://127.0.0.1:4840",
            **{key: f"ns=2;s=rig.{key[0]}" for key in ("y_node", "u_node", "x_node")},
            "target": "rig:Driver",
            "fail_safe": c.pick("plant_io.fail_safe", ("hold", "zero")),
            "timeout": c.num("plant_io.timeout", 0.001, 0.1),
            "certificate": "client.pem",
            "private_key": "client.key",
        }
    if _maybe(c, "choices"):
        doc["choices"] = {"note": "what the paper leaves open"}
    return doc


@dataclasses.dataclass(frozen=True)
class FloatOnlySchedule:
    """A gain schedule that takes one delay at a time (the batch engine calls it per run)."""

    def __call__(self, tau: float, Kp: float, Td: float) -> tuple[float, float]:
        if not isinstance(tau, float):
            raise TypeError("tau: a float")
        return Kp * math.exp(-2.0 * tau), Td + 0.3 * tau * tau


def _loss_model(c: Chooser, link: str, loaded: LossModel) -> LossModel:
    """The file's link, or (for a Bernoulli one) a Gilbert-Elliott channel built here."""
    if not isinstance(loaded, Bernoulli):
        return loaded
    if c.pick(f"{link} loss model", ("bernoulli", "gilbert-elliott")) == "bernoulli":
        return loaded
    cap = c.integer(f"{link}.cap", 0, 8) if _maybe(c, f"{link}.cap") else None
    p, r = c.num(f"{link}.ge.p", 0.0, 0.5), c.num(f"{link}.ge.r", 0.1, 1.0)
    h, k = c.num(f"{link}.ge.h", 0.0, 1.0), c.num(f"{link}.ge.k", 0.5, 1.0)
    return GilbertElliott(p, r, h, k, cap)


def _trace(seed: int, n: int, cfg: ControllerConfig) -> Realisation:
    """Runs of losses up to ``2 H + 4`` long; delays up to ``1.3 NT`` (some late), a third
    of them at an instant where rules meet: the period start, a fast tick, the DD waiting
    time, the last sample of the period, ``NT`` itself."""
    tm, H = cfg.timing, cfg.horizon
    LN = tm.steps_per_period
    rng = np.random.default_rng(seed)
    lost = {}
    for link in ("lr", "rl"):
        lost[link] = np.zeros(n, dtype=bool)
        i = int(rng.integers(0, 3))
        while i < n:
            run = int(rng.integers(1, 2 * H + 5))
            lost[link][i : i + run] = True
            i += run + int(rng.integers(1, 4))
    special = np.array([0, tm.L, tm.steps(cfg.wait_dd), LN - 1, LN])
    n_tau = rng.integers(0, int(1.3 * LN) + 1, n)
    n_tau = np.where(rng.random(n) < 1 / 3, rng.choice(special, n), n_tau)
    tau = n_tau * tm.t
    return Realisation(lost["lr"], lost["rl"], np.where(lost["rl"], np.nan, tau))


@dataclasses.dataclass(frozen=True)
class Case:
    """A scenario with its network realisations, ready for both simulators."""

    system: System
    network: NetworkModel
    seeds: tuple[int, ...]
    realisation: BatchRealisation  # drawn from network with seeds, or traces
    duration: float
    drawn: bool


def make_case(c: Chooser, doc: dict[str, Any]) -> Case:
    """Load ``doc`` and add what the loader cannot express."""
    sc = _load(doc)
    cfg = sc.config
    if c.pick("schedule type", ("loaded", "float only")) == "float only":
        cfg = dataclasses.replace(cfg, schedule=FloatOnlySchedule())
    plant, model = sc.plant(), sc.model
    where = c.pick("actuator nonlinearity in", ("plant and model", "plant only", "model only"))
    if where == "plant only":
        model = dataclasses.replace(model, actuation=Actuation())
    elif where == "model only":
        plant = dataclasses.replace(plant, actuation=Actuation())
    reference = sc.reference
    if sc.reference_y is not None and c.pick("reference used", ("x", "y")) == "y":
        reference = sc.reference_y
    system = System(cfg, plant, model, reference, sc.sensor, sc.estimator)
    tm = cfg.timing
    n = math.ceil(tm.steps(sc.duration) / tm.steps_per_period)
    seeds = tuple(sc.seed + i for i in range(c.integer("runs", 1, 5)))
    if c.pick("realisation", ("drawn", "trace")) == "trace":
        runs = [_trace(s, n, cfg) for s in seeds]
        if not sc.sensor.exact:  # the draws a trace replay takes from the seed
            runs = [r.with_noise(sensor_noise(s, n)) for r, s in zip(runs, seeds, strict=True)]
        return Case(system, sc.network, seeds, BatchRealisation.stack(runs), sc.duration, False)
    lr, rl = sc.network.lr, sc.network.rl
    net = NetworkModel(_loss_model(c, "lr", lr), _loss_model(c, "rl", rl), sc.network.delay)
    real = realise_batch(net, n, seeds, tm.t, sensor=sc.sensor)
    return Case(system, net, seeds, real, sc.duration, True)


def _toml(doc: dict[str, Any], prefix: str = "") -> str:
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v) if isinstance(v, str) else repr(v)

    out = [f"{k} = {value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            name = f"{prefix}.{k}" if prefix else k
            out += ["", f"[{name}]", _toml(v, name)]
    return "\n".join(out)


def _load(doc: dict[str, Any]):  # type: ignore[no-untyped-def]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "generated.toml"
        path.write_text(_toml(doc) + "\n")
        return load_scenario(path)


class _Draw:
    """The hypothesis chooser."""

    def __init__(self, draw: Callable[[st.SearchStrategy[Any]], Any]) -> None:
        self.draw = draw

    def pick(self, name: str, options: Sequence[V]) -> V:
        return self.draw(st.sampled_from(options))

    def num(self, name: str, lo: float, hi: float) -> float:
        return float(self.draw(st.floats(lo, hi, allow_nan=False)))

    def integer(self, name: str, lo: int, hi: int) -> int:
        # Uniform over the range (st.integers favours its ends), shrinking towards lo.
        return int(self.draw(st.sampled_from(range(lo, hi + 1))))


@st.composite
def cases(draw: Callable[[st.SearchStrategy[Any]], Any]) -> Case:
    c = _Draw(draw)
    return make_case(c, scenario_doc(c))


# --------------------------------------------------------------------------- agreement


def _scale(y: np.ndarray) -> float:
    """The size a tolerance is relative to: 1, or the largest ``|y|`` when larger."""
    return max(1.0, float(np.nanmax(np.abs(y), initial=0.0)))


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(case=cases())
def test_batch_agrees_with_reference(case: Case) -> None:
    """The agreement on 60 scenarios drawn by hypothesis (the same ones every run)."""
    _agree(case)


def test_batch_agrees_on_every_option() -> None:
    """The agreement on every probe: each value of each choice of the generator once."""
    probes = _probes()
    for label, case in zip(probes.labels, probes.cases, strict=True):
        try:
            _agree(case)
        except AssertionError as exc:
            raise AssertionError(f"probe {label!r}: {exc}") from None


@pytest.mark.parametrize("name", builtin_names())
def test_batch_agrees_on_builtin_scenarios(name: str) -> None:
    sc = load_scenario(name)
    tm, duration, seeds = sc.config.timing, 6.0, (1, 2, 3)
    n = math.ceil(tm.steps(duration) / tm.steps_per_period)
    real = realise_batch(sc.network, n, seeds, tm.t, sensor=sc.sensor)
    _agree(Case(sc.system(), sc.network, seeds, real, duration, True))


def _agree(case: Case) -> None:
    """y, u, E, O, J1 and J2 of every strategy and run agree with the reference simulator
    to 1e-9 of the response's size (1, or its largest value when larger): E and O within
    1e-9 of the size of the responses they compare, J1 and J2 within what those errors
    give through ``J = 100 - 100 v / w``."""
    strategies = list(STRATEGIES)
    real = case.realisation
    out = simulate_batch(case.system, strategies, real, duration=case.duration, keep_y=True)
    for i in range(len(real)):
        if case.drawn:
            one = case.network.realise(real.n_periods, case.seeds[i], case.system.config.timing.t)
            np.testing.assert_array_equal(real.lr_lost[i], one.lr_lost)
            np.testing.assert_array_equal(real.rl_lost[i], one.rl_lost)
            np.testing.assert_array_equal(real.tau[i], one.tau)
        if not case.system.sensor.exact:
            assert real.noise is not None
            want = sensor_noise(case.seeds[i], real.n_periods)
            np.testing.assert_array_equal(real.noise[i], want)
        run = real.run(i)
        results = {s: simulate(case.system, s, run, duration=case.duration) for s in strategies}
        summary = summarise(results, case.system.reference)
        y_nom = results["nominal"].y
        tol = {s: TOL * _scale(np.concatenate([results[s].y, y_nom])) for s in strategies}
        for s in strategies:
            ref = results[s]
            got_y, got_u = out.y[s][i], out.u[s][i]
            assert_allclose(got_y, ref.y, rtol=0, atol=TOL * _scale(ref.y), err_msg=f"{s} y")
            assert_allclose(got_u, ref.u, rtol=0, atol=TOL * _scale(ref.u), err_msg=f"{s} u")
            for metric in ("E", "O"):
                got, want = getattr(out, metric)[s][i], summary[s][metric]
                assert_allclose(got, want, rtol=0, atol=tol[s], err_msg=f"{s} {metric}")
            for metric, base in (("J1", "E"), ("J2", "O")):
                v, w = summary[s][base], summary["dd-np"][base]
                assert v is not None and w is not None
                if w <= tol["dd-np"]:
                    continue  # w is 0 within its tolerance, so J is not determined
                # dJ = 100 (dv / w + v dw / w^2)
                tol_j = 100.0 * (tol[s] / w + (v / w) * (tol["dd-np"] / w))
                got, want = getattr(out, metric)[s][i], summary[s][metric]
                assert_allclose(got, want, rtol=0, atol=tol_j, err_msg=f"{s} {metric}")


# --------------------------------------------------------------------------- coverage


class _Probe:
    """A deterministic chooser: the forced value of a choice, else one that a hash of the
    probe's ``seed`` and the choice's name picks; it records what it meets and takes."""

    def __init__(self, forced: dict[str, Any], seed: int) -> None:
        self.forced, self.seed = forced, seed
        self.met: dict[str, tuple[Any, ...]] = {}
        self.chosen: dict[str, Any] = {}

    def _u(self, name: str) -> float:
        return zlib.crc32(f"{self.seed}/{name}".encode()) / 2**32

    def pick(self, name: str, options: Sequence[V]) -> V:
        self.met[name] = tuple(options)
        v = options[int(self._u(name) * len(options))]
        if name in self.forced:
            want = self.forced[name]
            v = next((o for o in options if type(o) is type(want) and o == want), v)
        self.chosen[name] = v
        return v

    def num(self, name: str, lo: float, hi: float) -> float:
        return lo + self._u(name) * (hi - lo)

    def integer(self, name: str, lo: int, hi: int) -> int:
        return lo + int(self._u(name) * (hi - lo + 1))


class _Asked(dict):  # type: ignore[type-arg]
    """A table's keys, recording every key looked up."""

    def __init__(self, data: dict[str, Any], log: set[str]) -> None:
        super().__init__(data)
        self.log = log

    def __contains__(self, key: object) -> bool:
        self.log.add(str(key))
        return super().__contains__(key)

    def __getitem__(self, key: str) -> Any:
        self.log.add(key)
        return super().__getitem__(key)

    def get(self, key: str, default: Any = None) -> Any:
        self.log.add(key)
        return super().get(key, default)

    def pop(self, key: str, *default: Any) -> Any:
        self.log.add(key)
        return super().pop(key, *default)


@contextmanager
def _recording_loader() -> Iterator[tuple[dict[str, set[str]], dict[str, set[str]]]]:
    """Record, per table, the keys the scenario loader looks up, and per key the choices
    of a string it offers. It hooks the public table reader every table of a scenario file
    goes through, :class:`dualrate.scenarios.section.Section`: its constructor and
    ``string``, on the class, so whatever module builds a ``Section`` is seen."""
    asked: dict[str, set[str]] = defaultdict(set)
    offered: dict[str, set[str]] = defaultdict(set)
    init, string = Section.__init__, Section.string

    def recording_init(self: Section, file: str, path: str, data: Any) -> None:
        init(self, file, path, data)
        self.data = _Asked(self.data, asked[path])

    def recording_string(
        self: Section, key: str, default: str | None = None, choices: tuple[str, ...] = ()
    ) -> str:
        offered[f"{self.path}.{key}" if self.path else key].update(choices)
        return string(self, key, default, choices)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Section, "__init__", recording_init)
        mp.setattr(Section, "string", recording_string)
        yield asked, offered


@dataclasses.dataclass(frozen=True)
class _Probes:
    """The probes' scenario tables and cases, labelled by the choice each one forces; the
    choices met and taken; what the loader looked up (:func:`_recording_loader`)."""

    labels: list[str]
    docs: list[dict[str, Any]]
    cases: list[Case]
    met: set[tuple[str, str]]
    taken: set[tuple[str, str]]
    asked: dict[str, set[str]]
    offered: dict[str, set[str]]


_NOISY = {"sensor given": True, "sensor.quantum size": "positive"}
_NOISY |= {"sensor.noise_std size": "positive", "controller.H": "H > M", "realisation": "trace"}
SENSING_BASES: dict[str, dict[str, Any]] = {
    f"base: {measures} sensing, {kind}, noisy and quantised": {
        **_NOISY,
        "sensor.measures": measures,
        "estimator given": True,
        "estimator.kind": kind,
        "estimator.process_noise size": "positive",
    }
    for measures, kind in (("output", "kalman"), ("output", "difference"), ("state", "kalman"))
}
"""Probes that start from a noisy, quantised sensor, a prediction stage (``H > M``) and a
trace (with lost measurements): the combination the sensing rules need, which a probe that
changes one choice at a time from the hashed bases seldom meets."""


@functools.cache
def _probes() -> _Probes:
    """Walk every value of every choice of the generator: one probe per value, which makes
    the choices of the probe that met it, but this one; the new choices are made by a hash."""
    out = _Probes([], [], [], set(), set(), {}, {})
    todo: list[tuple[str, dict[str, Any]]] = [(f"base {i}", {}) for i in range(4)]
    todo += list(SENSING_BASES.items())
    with _recording_loader() as (asked, offered):
        while todo:
            label, forced = todo.pop(0)
            probe = _Probe(forced, len(out.labels))
            doc = scenario_doc(probe)
            out.cases.append(make_case(probe, doc))
            out.docs.append(doc)
            out.labels.append(label)
            out.taken.update((name, repr(v)) for name, v in probe.chosen.items())
            for name, options in probe.met.items():
                for o in options:
                    if (name, repr(o)) not in out.met:
                        out.met.add((name, repr(o)))
                        todo.append((f"{name} = {o!r}", {**probe.chosen, name: o}))
        out.asked.update(asked)
        out.offered.update(offered)
    return out


def _walk(doc: dict[str, Any], path: str, keys: dict[str, set[str]], values: dict[str, set[str]]):  # type: ignore[no-untyped-def]
    for key, v in doc.items():
        keys[path].add(key)
        name = f"{path}.{key}" if path else key
        if isinstance(v, dict):
            _walk(v, name, keys, values)
        elif isinstance(v, str):
            values[name].add(v)


def test_generator_sets_every_key_the_loader_reads() -> None:
    docs, asked, offered = _probes().docs, _probes().asked, _probes().offered
    keys: dict[str, set[str]] = defaultdict(set)
    values: dict[str, set[str]] = defaultdict(set)
    for doc in docs:
        _walk(doc, "", keys, values)
    unset = sorted(f"{p}.{k}" if p else k for p, ks in asked.items() for k in ks - keys[p])
    assert not unset, f"the scenario loader reads keys the generator never sets: {unset}"
    undrawn = sorted(f"{k} = {v!r}" for k, vs in offered.items() for v in vs - values[k])
    assert not undrawn, f"the scenario loader accepts values the generator never draws: {undrawn}"


def _options(hint: Any) -> tuple[Any, ...] | None:
    """The values of a ``Literal`` (or ``bool``) type, ``None`` for any other type."""
    if hint is bool:
        return (False, True)
    if typing.get_origin(hint) is Literal:
        return typing.get_args(hint)
    return None


def _fields_seen(obj: Any, seen: dict[tuple[type, str], set[str]]) -> None:
    """``repr`` of every field of ``obj`` and of the dataclasses it holds, per class."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        seen[(type(obj), f.name)].add(repr(v))
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            _fields_seen(v, seen)


def _concrete(module: Any, base: type) -> set[type]:
    return {
        obj
        for name in getattr(module, "__all__", dir(module))
        if inspect.isclass(obj := getattr(module, name))
        and issubclass(obj, base)
        and not inspect.isabstract(obj)
    }


def test_generator_draws_every_option() -> None:
    """Every Literal and bool field takes each of its values, every other field of the
    dataclasses a case is made of takes two or more, and every loss model and delay law
    of the network package is drawn."""
    probes = _probes()
    made = probes.cases
    seen: dict[tuple[type, str], set[str]] = defaultdict(set)
    drawn: set[type] = set()
    for case in made:
        _fields_seen(case.system, seen)
        _fields_seen(case.network, seen)
        drawn |= {type(case.network.lr), type(case.network.rl), type(case.network.delay)}
    problems = []
    for cls in sorted({cls for cls, _ in seen}, key=lambda c: c.__name__):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            values, options = seen[(cls, f.name)], _options(hints[f.name])
            if options is not None and {repr(o) for o in options} - values:
                missing = sorted({repr(o) for o in options} - values)
                problems.append(f"{cls.__name__}.{f.name}: {', '.join(missing)} never drawn")
            elif options is None and len(values) < 2:
                problems.append(f"{cls.__name__}.{f.name}: never varied")
    for module, base in ((loss_models, LossModel), (delay_laws, delay_laws.DelayLaw)):
        for cls in sorted(_concrete(module, base) - drawn, key=lambda c: c.__name__):
            problems.append(f"{module.__name__}.{cls.__name__}: never drawn")
    for name, option in sorted(probes.met - probes.taken):
        problems.append(f"the generator's choice {name!r} never takes {option}")
    assert ControllerConfig in {cls for cls, _ in seen} and Timing in {cls for cls, _ in seen}
    assert not problems, "options the generator does not draw:\n" + "\n".join(problems)


RULES = (
    "a packet after its period (late)",
    "a packet after the DD waiting time",
    "a packet at the DD waiting time",
    "a run of control losses longer than H",
    "a lost measurement with a prediction stage",
    "an actuator nonlinearity",
    "a lost measurement with an estimator",
    "a noisy quantised measurement",
)


def _features(case: Case) -> set[str]:
    cfg, real = case.system.config, case.realisation
    tm = cfg.timing
    LN, n_wait = tm.steps_per_period, tm.steps(cfg.wait_dd)
    with np.errstate(invalid="ignore"):
        n = np.rint(real.tau / tm.t)
    out = set()
    if (n >= LN).any():
        out.add("a packet after its period (late)")
    if ((n > n_wait) & (n < LN)).any():
        out.add("a packet after the DD waiting time")
    if (n == n_wait).any() and n_wait < LN:
        out.add("a packet at the DD waiting time")
    for lost in real.rl_lost:
        runs = Realisation(lost, lost, np.zeros(len(lost))).runs("rl")
        if cfg.horizon > 0 and any(length > cfg.horizon for _, length in runs):
            out.add("a run of control losses longer than H")
    if real.lr_lost.any() and cfg.horizon > 0:
        out.add("a lost measurement with a prediction stage")
    if not case.system.plant.actuation.is_linear:
        out.add("an actuator nonlinearity")
    if real.lr_lost.any() and case.system.new_estimator(prediction=True) is not None:
        out.add("a lost measurement with an estimator")
    sensor = case.system.sensor
    if sensor.quantum > 0 and sensor.noise_std > 0 and real.noise is not None:
        out.add("a noisy quantised measurement")
    return out


def test_probes_exercise_the_rules() -> None:
    """The probes reach the rules where the engines could part: late packets, packets at
    and after the DD waiting time, loss runs beyond the horizon, lost measurements."""
    seen = set().union(*(_features(c) for c in _probes().cases))
    assert seen == set(RULES), f"never reached: {set(RULES) - seen}"
