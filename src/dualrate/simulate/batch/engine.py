"""The batch engine: the plant's matrices, the period loop, the metrics (:class:`BatchEngine`).

Inside a sensor period the plant input is piecewise constant, so the outputs of the period
are a linear function of the state at its start and of the *changes* of the effective input
at the event instants: ``y_l = C A^l x_0 + sum_e dw_e C Gam_{l - n_e}``
(``Gam_m = sum_{i<m} A^i B``, ``Gam_m = 0`` for ``m <= 0``). :class:`PeriodResponse` holds
this for all runs as the rows ``BT`` and the columns ``XT`` of a product plus, over the samples
where the packets' arrival instants differ, a gather; the compiled kernel
:func:`~dualrate.simulate.batch.kernel.period_outputs` forms the samples and folds them into
the metrics.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> from dualrate.simulate.batch import realise_batch
>>> sc = load_scenario("paper")
>>> real = realise_batch(sc.network, 10, seeds=[1, 2], t=sc.config.timing.t)
>>> out = BatchEngine(sc.system(), duration=2.0).run(["dd-p"], real, keep_y=True)
>>> out.y["dd-p"].shape, sorted(out.E)
((2, 2000), ['dd-np', 'dd-p', 'nominal'])
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from dualrate.plant import FloatArray
from dualrate.simulate.batch.arrays import IntArray, actuator_fn
from dualrate.simulate.batch.kernel import NO_OUTPUT, NO_ROWS, NO_VALUES, period_outputs
from dualrate.simulate.batch.lanes import Lane, arrivals
from dualrate.simulate.batch.realisation import BatchRealisation
from dualrate.simulate.batch.result import BatchResult, relative_index_runs
from dualrate.strategies import STRATEGIES, get
from dualrate.system import System


@dataclass(frozen=True)
class PeriodResponse:
    """One lane's outputs over a period, transposed: ``BT @ XT`` (samples x runs), plus
    ``dP * TabT[n_lo:n_hi, n_pkt]`` on the samples ``n_lo .. n_hi - 1`` of ``window``
    (``(n_lo, n_hi, n_pkt, dP)``), where the packets' arrival instants differ.

    :meth:`BatchEngine.fold` hands it to the kernel."""

    XT: FloatArray
    BT: FloatArray
    window: tuple[int, int, IntArray, FloatArray] | None


@dataclass(frozen=True)
class NominalRun:
    """The nominal loop's output and commanded action at every basic period ``(n_steps,)``,
    and the output's extremes: the same for every run, since nominal sees no network."""

    y: FloatArray
    u: FloatArray
    ymax: float
    ymin: float


class BatchEngine:
    """Precomputed matrices of one :class:`System` for batch runs.

    Parameters
    ----------
    system : System
        Controller, plant, model and reference.
    duration : float
        Seconds simulated per run.
    """

    def __init__(self, system: System, duration: float) -> None:
        self.system = system
        self.config = system.config
        self.tm = tm = system.config.timing
        self.n_steps = tm.steps(duration)
        if self.n_steps < 1:
            raise ValueError("duration: must cover at least one basic period")
        self.LN = LN = tm.steps_per_period
        self.n_periods = math.ceil(self.n_steps / LN)
        plant = system.plant
        d = plant.discretise(tm.t)
        self.nx = plant.order
        seg = plant.segments(tm.t, LN)
        self.C = d.C[0].copy()
        self.Apow = seg.Apow[LN].copy()
        self.Gam = seg.Gam  # (LN+1, nx)
        self.GamT = np.ascontiguousarray(seg.Gam.T)  # (nx, LN+1)
        self.CA = seg.CA[:LN]  # (LN, nx)
        # Tab[n, l] = C Gam[l - n] for l >= n (0 otherwise); row LN is all zeros.
        CG = seg.CG
        idx = np.arange(LN)[None, :] - np.arange(LN + 1)[:, None]
        self.Tab = np.where(idx >= 0, CG[np.clip(idx, 0, LN)], 0.0)
        self.TabT = np.ascontiguousarray(self.Tab.T)
        self.actuate = actuator_fn(plant)
        self._tails: dict[int, FloatArray] = {}
        self._nominal: NominalRun | None = None
        H = system.config.horizon
        NT = tm.NT
        # r(k NT) at index k + 1, k = -1 .. n_periods + H - 1
        self.refs = np.array(
            [float(system.reference(k * NT)) for k in range(-1, self.n_periods + H + 1)]
        )

    def nominal(self) -> NominalRun:
        """The nominal run (:class:`NominalRun`), simulated on the first call: it sees no
        network and no sensor draws (``Realisation.ideal``: ``z = 0``)."""
        if self._nominal is None:
            lane = Lane(self, "nominal", 1)
            lane.start_at_rest()
            LN, n_steps = self.LN, self.n_steps
            y, u = np.empty((1, n_steps)), np.empty(n_steps)
            u_buf = np.empty((LN, 1))
            no_loss = np.zeros(1, dtype=bool)
            zero_tau = np.zeros(1, dtype=np.int64)
            zeros = np.zeros(LN)
            for k in range(self.n_periods):
                lo = k * LN
                width = min(LN, n_steps - lo)
                out = lane.period(k, no_loss, no_loss, zero_tau, u_buf)
                self.fold(self._response(lane, *out), zeros[:width], lane, y[:, lo : lo + width])
                u[lo : lo + width] = u_buf[:width, 0]
            y = y[0]
            self._nominal = NominalRun(y, u, float(y.max()), float(y.min()))
        return self._nominal

    def _response(
        self, lane: Lane, dW: FloatArray, dP: FloatArray, n_pkt: IntArray
    ) -> PeriodResponse:
        """The period's outputs (from :meth:`Lane.period`'s input changes); advances
        ``lane.xT`` to the period's end. The reference simulator advances the plant from
        event to event with :meth:`dualrate.plant.Segments.advance`; this is the same sum for
        all runs at once."""
        LN, nx = self.LN, self.nx
        nf = dW.shape[0]
        got = n_pkt < LN
        BT = lane.BT_fixed
        window: tuple[int, int, IntArray, FloatArray] | None = None
        tail = False
        if got.any():
            n_lo = int(n_pkt[got].min())
            n_hi = int(n_pkt[got].max()) + 1
            tail = n_hi < LN
            # Columns n_lo .. n_hi - 1, where arrival instants differ: a gather.
            window = (n_lo, n_hi, n_pkt, dP)
        XT = np.empty((nx + nf + (nx + 1 if tail else 0), lane.R))
        XT[:nx] = lane.xT
        XT[nx : nx + nf] = dW
        if window is not None:
            n_hi = window[1]
            if tail:
                # From n_hi on the packet's input change acts through the state at n_hi:
                # C Gam[l - n] = C A^(l - n_hi) Gam[n_hi - n] + C Gam[l - n_hi].
                idx = np.maximum(n_hi - n_pkt, 0)
                np.multiply(
                    np.take(self.GamT, idx, axis=1, mode="clip"), dP, out=XT[nx + nf : 2 * nx + nf]
                )
                XT[-1] = dP
                BT = np.concatenate([BT, self._tail(n_hi)], axis=1)
        xT = self.Apow @ lane.xT + lane.gamT_fixed @ dW
        if window is not None:
            xT += np.take(self.GamT, LN - np.minimum(n_pkt, LN), axis=1, mode="clip") * dP
        lane.xT = xT
        return PeriodResponse(XT, BT, window)

    def fold(
        self,
        resp: PeriodResponse,
        y_nom: FloatArray,
        lane: Lane,
        Y: FloatArray = NO_OUTPUT,
    ) -> None:
        """The first ``len(y_nom)`` output samples of a period's response, folded into the
        lane's metrics (``E``, ``ymax``, ``ymin``) against nominal's ``y_nom``, and written
        to ``Y`` (``(runs, samples)``) if it is given: :func:`period_outputs`."""
        if resp.window is None:
            n_lo = n_hi = 0
            rows, dP = NO_ROWS, NO_VALUES
        else:
            n_lo, n_hi, rows, dP = resp.window
        period_outputs(
            resp.BT, resp.XT, self.TabT, n_lo, n_hi, rows, dP, y_nom, lane.E, lane.ymax,
            lane.ymin, Y,
        )  # fmt: skip

    def _tail(self, n_hi: int) -> FloatArray:
        tail = self._tails.get(n_hi)
        if tail is None:
            LN, nx = self.LN, self.nx
            tail = np.zeros((LN, nx + 1))
            tail[n_hi:, :nx] = self.CA[: LN - n_hi]
            tail[n_hi:, nx] = self.Tab[0, : LN - n_hi]
            self._tails[n_hi] = tail
        return tail

    def run(
        self,
        strategies: Sequence[str],
        realisation: BatchRealisation,
        *,
        keep_y: bool = False,
        progress: Callable[[float], None] | None = None,
    ) -> BatchResult:
        """Simulate ``strategies`` on every run of ``realisation`` (all in one batch).

        Nominal and DD-NP are always simulated too, since E and O are taken against
        nominal and J1 and J2 against DD-NP of the same run; nominal, which sees no
        network, is the same for every run and is simulated once. The controller logic runs on
        all runs at once; the output samples are formed and reduced by the compiled kernel
        (:meth:`fold`), which keeps none of them. E and O mirror
        :func:`dualrate.metrics.accumulated_error` and
        :func:`~dualrate.metrics.overshoot_deviation`, reduced period by period (they take
        whole responses, which are not kept). ``keep_y`` keeps every output and action
        (memory ``runs x steps``). ``progress`` is called after each sensor period with the
        runs' share finished in it (``R / n_periods``).
        """
        for s in strategies:
            get(s)
        names = ["nominal", "dd-np"] + [s for s in STRATEGIES if s in strategies]
        names = list(dict.fromkeys(names))
        R = len(realisation)
        if realisation.n_periods < self.n_periods:
            raise ValueError(
                f"realisation: {realisation.n_periods} periods, the duration needs {self.n_periods}"
            )
        nominal = self.nominal()
        lanes = [Lane(self, n, R) for n in names[1:]]
        for lane in lanes:
            lane.start_at_rest()
        LN, n_steps = self.LN, self.n_steps
        ys = {n: np.empty((R, n_steps)) for n in names} if keep_y else {}
        us = {lane.name: np.empty((R, n_steps)) for lane in lanes} if keep_y else {}
        u_bufs = {lane.name: np.empty((LN, R)) for lane in lanes} if keep_y else {}
        n_tau_all = arrivals(self.tm, realisation.tau)
        for k in range(self.n_periods):
            lo = k * LN
            width = min(LN, n_steps - lo)
            cols = slice(lo, lo + width)
            y_nom = nominal.y[cols]
            lr, rl, nt = realisation.lr_lost[:, k], realisation.rl_lost[:, k], n_tau_all[:, k]
            z = realisation.z(k)
            for lane in lanes:
                out = lane.period(k, lr, rl, nt, u_bufs.get(lane.name), z)
                resp = self._response(lane, *out)
                if keep_y:
                    us[lane.name][:, cols] = u_bufs[lane.name][:width].T
                    self.fold(resp, y_nom, lane, ys[lane.name][:, cols])
                else:
                    self.fold(resp, y_nom, lane)
            if progress is not None:
                progress(R / self.n_periods)
        if keep_y:
            ys["nominal"][:] = nominal.y
            us["nominal"] = np.broadcast_to(nominal.u, (R, n_steps)).copy()
        res = BatchResult(steps=n_steps * (1 + R * len(lanes)), y=ys, u=us)
        nom_max = np.full(R, nominal.ymax)
        nom_min = np.full(R, nominal.ymin)
        metrics = [("nominal", np.zeros(R), nom_max, nom_min)]
        metrics += [(lane.name, lane.E, lane.ymax, lane.ymin) for lane in lanes]
        for name, E, ymax, ymin in metrics:
            res.E[name] = E
            res.O[name] = np.maximum(np.abs(ymax - nom_max), np.abs(ymin - nom_min))
            res.ymax[name] = ymax
            res.ymin[name] = ymin
        for name in names:
            res.J1[name] = relative_index_runs(res.E[name], res.E["dd-np"])
            res.J2[name] = relative_index_runs(res.O[name], res.O["dd-np"])
        return res


def simulate_batch(
    system: System,
    strategies: Sequence[str],
    realisation: BatchRealisation,
    *,
    duration: float,
    chunk: int = 10000,
    keep_y: bool = False,
    progress: Callable[[float], None] | None = None,
) -> BatchResult:
    """Simulate ``strategies`` (plus nominal and DD-NP) on every run, ``chunk`` runs at a time.

    Parameters
    ----------
    system : System
        Controller, plant, model and reference.
    strategies : sequence of str
        Any of ``"nominal"``, ``"dd-np"``, ``"dd-p"``, ``"di-p"``.
    realisation : BatchRealisation
        Losses and delays of every run.
    duration : float
        Seconds per run.
    chunk : int
        Runs simulated together (memory is proportional to it, not to the run count).
    keep_y : bool
        Keep every output sample and action (memory ``runs x steps``; for tests).
    progress : callable or None
        Called after each sensor period with the runs' share finished (a float; the calls
        add up to the number of runs).
    """
    if chunk < 1:
        raise ValueError("chunk: must be positive")
    engine = _engine(system, duration)
    out = BatchResult()
    # One core per engine: the products are small, and BLAS threads only contend.
    with threadpool_limits(limits=1, user_api="blas"):
        for sl in _chunks(len(realisation), chunk):
            out.extend(
                engine.run(strategies, realisation.select(sl), keep_y=keep_y, progress=progress)
            )
    return out


_LAST: tuple[System, float, BatchEngine] | None = None
"""The last engine :func:`simulate_batch` built, with its system and duration."""


def _engine(system: System, duration: float) -> BatchEngine:
    """The engine of ``(system, duration)``, reused from the last call when they are equal
    (a frozen dataclass compares its fields): the chunks of a Monte Carlo, each a task of
    its own, then share the matrices and the nominal run."""
    global _LAST
    if _LAST is not None and _LAST[1] == duration:
        try:
            same = bool(_LAST[0] == system)
        except (TypeError, ValueError):  # a field without a plain ==
            same = False
        if same:
            return _LAST[2]
    engine = BatchEngine(system, duration)
    _LAST = (system, duration, engine)
    return engine


def _chunks(n: int, size: int) -> Iterator[slice]:
    for lo in range(0, n, size):
        yield slice(lo, min(n, lo + size))
