"""Reference simulator: drives the sans-I/O nodes at the basic period ``t``.

Within each sensor period the driver walks the actuator's
:class:`~dualrate.nodes.PeriodSchedule` (period start, fast ticks ``jT``, the packet's
arrival at ``tau``, the DD waiting time) and the plant is advanced exactly between events,
where the action is constant, using precomputed powers of the ZOH model at ``t``.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> sc = load_scenario("paper")
>>> res = simulate(sc.system(), "nominal", duration=2.0)
>>> res.y.shape
(2000,)
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dualrate.config import ControllerConfig, Timing
from dualrate.estimation import applied_pieces
from dualrate.messages import Measurement
from dualrate.network.realisation import Realisation
from dualrate.nodes import Action, Actuator, RemoteController, start_at_rest
from dualrate.plant import FloatArray
from dualrate.references import sample
from dualrate.simulate.result import SimulationResult
from dualrate.strategies import BASELINES, get
from dualrate.system import System


def simulate(
    system: System,
    strategy: str,
    realisation: Realisation | None = None,
    *,
    duration: float,
) -> SimulationResult:
    """Simulate one strategy over ``duration`` seconds.

    Parameters
    ----------
    system : System
        Controller, plant, model and reference.
    strategy : str
        ``"nominal"``, ``"dd-np"``, ``"dd-p"``, ``"di-p"``, or a baseline
        (``"single-rate-nt"``, ``"conventional-t"``).
    realisation : Realisation or None
        Losses and delays per sensor period; required for networked strategies and
        ignored by nominal and the baselines.
    duration : float
        Seconds; the result has one sample per basic period from ``t = 0``.
    """
    if strategy in BASELINES:
        return _baseline(system, strategy, duration)
    strat = get(strategy)
    cfg = system.config
    tm = cfg.timing
    n_steps = tm.steps(duration)
    if n_steps < 1:
        raise ValueError("duration: must cover at least one basic period")
    LN = tm.steps_per_period
    n_periods = math.ceil(n_steps / LN)
    if not strat.networked:
        real = Realisation.ideal(n_periods)
    elif realisation is None:
        raise ValueError("realisation: required for a networked strategy")
    elif len(realisation) < n_periods:
        raise ValueError(f"realisation: {len(realisation)} periods, the duration needs {n_periods}")
    else:
        real = realisation

    remote = RemoteController.for_system(system, strat)
    act = Actuator(cfg, strat.kind)
    schedule = act.schedule
    sensor = system.sensor
    plant = system.plant
    seg = plant.segments(tm.t, LN)
    actuate = plant.actuation.on_floats()
    C = plant.discretise(tm.t).C[0]
    x = np.zeros(plant.order)
    y = np.empty(n_periods * LN)
    # The action in force from each of these instants on (u, run-length: filled at the end).
    u_from: list[int] = []
    u_value: list[float] = []
    sources: list[str] = []
    start_at_rest(remote, act, y=float(C @ x), x=tuple(x))
    # What the actuator applied over the previous period, for the remote's estimator.
    log: list[tuple[int, float]] = [(0, act.value)]
    states = np.empty((n_periods, plant.order))
    estimates = np.empty((n_periods, plant.order)) if remote.estimator is not None else None

    # The realisation as lists of Python scalars (the same values, read per period).
    lr_lost, rl_lost, tau = (a.tolist() for a in (real.lr_lost, real.rl_lost, real.tau))
    advance, on_event, seconds, NT = seg.advance, act.on_event, schedule.seconds, tm.NT
    for k in range(n_periods):
        base = k * LN
        now0 = k * NT
        y_k, x_k = sensor.sample(float(C @ x), tuple(x.tolist()), real.z(k))
        applied = applied_pieces(log) if remote.estimates else ()
        meas = Measurement(k=k, y=y_k, x=x_k, u_last=act.value, applied=applied)
        pkt = remote.on_timeout(k, now0) if lr_lost[k] else remote.on_measurement(meas, now0)
        states[k] = x
        if estimates is not None and remote.estimator is not None:
            estimates[k] = remote.estimator.x
        arrives = pkt is not None and not rl_lost[k]
        n_pkt = schedule.arrival(tau[k]) if arrives else None
        pos = 0
        log = [(0, act.value)]
        for n, ev, j in schedule.with_packet(n_pkt):
            if n > pos:
                y[base + pos : base + n], x = advance(x, float(actuate(act.value)), n - pos)
                u_from.append(base + pos)
                u_value.append(act.value)
                pos = n
            a = on_event(ev, j, now0 + seconds(n), pkt)
            if isinstance(a, Action):
                log.append((n, a.value))
        y[base + pos : base + LN], x = advance(x, float(actuate(act.value)), LN - pos)
        u_from.append(base + pos)
        u_value.append(act.value)
        sources.append(act.source)
    u_from.append(n_periods * LN)
    u = np.repeat(np.array(u_value, dtype=float), np.diff(u_from))

    t, r = _time_and_reference(system.reference, n_steps, tm.t)
    return SimulationResult(
        strategy,
        t,
        r,
        y[:n_steps],
        u[:n_steps],
        tuple(sources),
        real.truncated(n_periods),
        tm.NT,
        states,
        estimates,
    )


_SAMPLED: dict[tuple[Callable[[float], float], int, float], tuple[FloatArray, FloatArray]] = {}
"""The last results of :func:`_time_and_reference`."""


def _time_and_reference(
    reference: Callable[[float], float], n_steps: int, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The instants ``l t`` and the reference at them, sampled once per reference and
    length, read-only (every simulation of it shares them); an unhashable reference is
    sampled each time."""
    key = (reference, n_steps, dt)
    try:
        hit = _SAMPLED.get(key)
    except TypeError:
        t = np.arange(n_steps, dtype=np.float64) * dt
        return t, sample(reference, t)
    if hit is None:
        t = np.arange(n_steps, dtype=np.float64) * dt
        hit = (t, sample(reference, t))
        for a in hit:
            a.setflags(write=False)
        if len(_SAMPLED) >= 8:
            _SAMPLED.clear()
        _SAMPLED[key] = hit
    return hit


def _baseline(system: System, name: str, duration: float) -> SimulationResult:
    """Single-rate PID (N = 1) at NT, or the conventional PID at T, with no network."""
    cfg = system.config
    tm = cfg.timing
    period = tm.NT if name == "single-rate-nt" else tm.T
    timing = Timing(T=period, N=1, t=tm.t)
    base_cfg = ControllerConfig(timing, Kp=cfg.Kp, Td=cfg.Td, Ti=cfg.Ti, M=0)
    res = simulate(
        System(base_cfg, system.plant, system.model, system.reference), "nominal", duration=duration
    )
    return SimulationResult(name, res.t, res.r, res.y, res.u, res.source, res.realisation, tm.NT)
