"""Reference simulator: drives the sans-I/O nodes at the basic period ``t``.

Within each sensor period the scheduler raises the events of the period in time order
(period start, fast ticks ``jT``, the packet's arrival at ``tau``, the DD waiting time)
and the plant is advanced exactly between events, where the action is constant, using
precomputed powers of the ZOH model at ``t``.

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
from dataclasses import dataclass

import numpy as np

from dualrate.config import ControllerConfig, Timing
from dualrate.messages import Measurement
from dualrate.network.realisation import Realisation
from dualrate.nodes import Actuator, RemoteController
from dualrate.plant import Plant, Segments
from dualrate.references import sample
from dualrate.simulate.result import SimulationResult
from dualrate.strategies import BASELINES, get


@dataclass(frozen=True)
class System:
    """Everything a run needs besides the strategy and the network realisation.

    Attributes
    ----------
    config : ControllerConfig
        Controller.
    plant : Plant
        The real plant (with its actuator nonlinearities and any mismatch).
    model : Plant
        The model the prediction stage uses.
    reference : callable
        ``r(t)``.
    """

    config: ControllerConfig
    plant: Plant
    model: Plant
    reference: Callable[[float], float]


_BEGIN, _TICK, _PACKET, _TIMEOUT = 0, 1, 2, 3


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
    LN, L, N = tm.steps_per_period, tm.L, tm.N
    n_periods = math.ceil(n_steps / LN)
    if not strat.networked:
        real = Realisation.ideal(n_periods)
    elif realisation is None:
        raise ValueError("realisation: required for a networked strategy")
    elif len(realisation) < n_periods:
        raise ValueError(f"realisation: {len(realisation)} periods, the duration needs {n_periods}")
    else:
        real = realisation

    remote = RemoteController(
        cfg, system.model, strat.kind, system.reference, prediction=strat.prediction
    )
    act = Actuator(cfg, strat.kind)
    plant = system.plant
    seg = Segments.build(plant.discretise(tm.t), LN)
    C = plant.discretise(tm.t).C[0]
    x = np.zeros(plant.order)
    y = np.empty(n_periods * LN)
    u = np.empty(n_periods * LN)
    sources: list[str] = []
    n_wait = None if act.timeout is None else tm.steps(act.timeout)
    # The loop is at rest before t = 0: the actuator holds the packet of period -1.
    act.prime(remote.on_measurement(Measurement(k=-1, y=float(C @ x), x=tuple(x))))

    for k in range(n_periods):
        base = k * LN
        now0 = k * tm.NT
        meas = Measurement(k=k, y=float(C @ x), x=tuple(float(v) for v in x), u_last=act.value)
        pkt = remote.on_timeout(k, now0) if real.lr_lost[k] else remote.on_measurement(meas, now0)
        events: list[tuple[int, int, int]] = [(0, _BEGIN, 0)]
        events += [(j * L, _TICK, j) for j in range(1, N)]
        if pkt is not None and not real.rl_lost[k]:
            n_tau = tm.steps(float(real.tau[k]))
            if n_tau < LN:
                events.append((n_tau, _PACKET, 0))
        if n_wait is not None and n_wait < LN:
            events.append((n_wait, _TIMEOUT, 0))
        events.sort()
        pos = 0
        for n, ev, j in events:
            if n > pos:
                y[base + pos : base + n], x = seg.advance(
                    x, float(plant.actuate(act.value)), n - pos
                )
                u[base + pos : base + n] = act.value
                pos = n
            now = now0 + n * tm.t
            if ev == _BEGIN:
                act.begin_period(k, now)
            elif ev == _TICK:
                act.on_tick(j, now)
            elif ev == _PACKET:
                assert pkt is not None
                act.on_packet(pkt, now)
            else:
                act.on_timeout(now)
        y[base + pos : base + LN], x = seg.advance(x, float(plant.actuate(act.value)), LN - pos)
        u[base + pos : base + LN] = act.value
        sources.append(act.source)

    t = np.arange(n_steps, dtype=np.float64) * tm.t
    r = sample(system.reference, t)
    return SimulationResult(
        strategy, t, r, y[:n_steps], u[:n_steps], tuple(sources), real.truncated(n_periods), tm.NT
    )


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
