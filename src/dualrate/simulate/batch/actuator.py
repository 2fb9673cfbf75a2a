"""The actuator (the local side) for all runs at once: :class:`BatchActuator`.

Sources are small integers, the names of :data:`dualrate.nodes.Source` in
:data:`SOURCE_NAMES`.

Examples
--------
>>> import numpy as np
>>> from dualrate.config import ControllerConfig, Timing
>>> cfg = ControllerConfig(Timing(T=0.1, N=2, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=3)
>>> act = BatchActuator(cfg, "di", R=2)
>>> act.start_at_rest(np.array([[0.0, 0.1], [0.0, 0.2]]))
>>> act.begin_period(0, now=0.0)
>>> [SOURCE_NAMES[s] for s in act.source], act.value.round(4).tolist()
(['predicted', 'predicted'], [1.32, 2.64])
"""

from __future__ import annotations

import numpy as np

from dualrate.config import ControllerConfig
from dualrate.controllers.pd import PDKind
from dualrate.period import Event
from dualrate.plant import FloatArray
from dualrate.simulate.batch.arrays import BoolArray, IntArray, pd_action, pd_gains

ACTUAL, PREDICTED, HELD, FALLBACK = (np.int8(v) for v in range(4))
SOURCE_NAMES = ("actual", "predicted", "held", "fallback")


class BatchActuator:
    """Mirrors :class:`dualrate.nodes.Actuator` for ``R`` runs.

    Every attribute of the scalar actuator is an array over runs, except the period index
    ``k``, which all runs share. The stored packet is ``(stored_k, stored_u)``; there is
    always one, since the actuator starts at rest (:meth:`start_at_rest`). ``source`` is
    changed in place (``np.copyto``, cheaper than a new array of small integers).

    Parameters
    ----------
    config : ControllerConfig
        Gains, timing, schedule and fallback.
    kind : {"di", "dd"}
        The PD kind.
    R : int
        Runs.
    """

    def __init__(self, config: ControllerConfig, kind: PDKind, R: int) -> None:
        tm = config.timing
        self.config = config
        self.kind = kind
        self.R = R
        self.N, self.L = tm.N, tm.L
        self.rows = np.arange(R)
        self.k = -1
        self.stored_k = np.full(R, -1, dtype=np.int64)
        self.stored_u = np.zeros((R, 1))
        self.value = np.zeros(R)
        self.source = np.full(R, FALLBACK, dtype=np.int8)
        self.u_prev = np.zeros(R)
        self.u_cur = np.zeros(R)
        self.has_cur = np.zeros(R, dtype=bool)  # u_cur is not None
        self.pd_default = pd_gains(config, None, (R,))
        self.pd_K, self.pd_d = self.pd_default
        self.pd_timeout = pd_gains(config, config.wait_dd, (R,)) if kind == "dd" else None
        self.arrived = np.zeros(R, dtype=bool)
        self.fallback_from = np.zeros(R)
        self.fallback_at = np.zeros(R)

    def start_at_rest(self, pkt: FloatArray) -> None:
        """Mirrors :meth:`dualrate.nodes.Actuator.start_at_rest`: every run holds its packet
        ``u_pi`` of period -1 (``pkt``, ``(R, H + 1)``)."""
        self.stored_u = pkt
        self.stored_k[:] = -1
        self.k = -1
        self.u_cur = pkt[:, 0].copy()
        self.has_cur[:] = True
        self.source[:] = ACTUAL

    def _estimate(self, k: int) -> tuple[FloatArray, BoolArray]:
        """Mirrors ``Actuator._estimate`` (and ``ControlPacket.estimate``): the stored
        packet's action for period k, and where it has one."""
        width = self.stored_u.shape[1]
        i = k - self.stored_k
        valid = (i >= 1) & (i < width)
        est = self.stored_u[self.rows, np.minimum(np.maximum(i, 0), width - 1)]
        return est, valid

    def _fallback(self, mask: BoolArray, now: float) -> None:
        """Mirrors ``Actuator._fallback`` on the runs of ``mask``."""
        cfg = self.config
        new = mask & (self.source != FALLBACK)
        self.fallback_from = np.where(new, self.value, self.fallback_from)
        self.fallback_at = np.where(new, now, self.fallback_at)
        if cfg.fallback == "zero":
            self.value = np.where(mask, 0.0, self.value)
        elif cfg.fallback == "ramp":
            frac = np.maximum(0.0, 1.0 - (now - self.fallback_at) / cfg.ramp_time)
            self.value = np.where(mask, self.fallback_from * frac, self.value)
        np.copyto(self.source, FALLBACK, where=mask)

    def begin_period(self, k: int, now: float) -> None:
        """Mirrors :meth:`dualrate.nodes.Actuator.begin_period`."""
        self.u_prev = np.where(self.has_cur, self.u_cur, self.u_prev)
        self.k = k
        self.arrived[:] = False
        self.pd_K, self.pd_d = self.pd_default
        self.has_cur[:] = False
        if self.kind == "dd":
            # A packet is always stored (start at rest): the previous action is held.
            self.source[:] = HELD
            return
        est, valid = self._estimate(k)
        self.u_cur = np.where(valid, est, self.u_cur)
        self.has_cur = valid.copy()
        act = pd_action(self.pd_K, self.pd_d, est, self.u_prev)  # PD.slot(0, ...)
        self.value = np.where(valid, act, self.value)
        # Actuator._waits_for_packet: packets without estimates, the previous one arrived
        waits = ~valid & (self.stored_u.shape[1] == 1) & (self.stored_k == k - 1)
        np.copyto(self.source, PREDICTED, where=valid)
        np.copyto(self.source, HELD, where=waits)
        self._fallback(~valid & ~waits, now)

    def on_tick(self, j: int, now: float) -> None:
        """Mirrors :meth:`dualrate.nodes.Actuator.on_tick` (``j >= 1``)."""
        hc = self.has_cur
        act = pd_action(self.pd_K, self.pd_d, self.u_cur, self.u_cur)  # PD.slot(j >= 1, ...)
        self.value = np.where(hc, act, self.value)
        src = np.where(self.arrived, ACTUAL, PREDICTED)
        np.copyto(self.source, src, where=hc)
        self._fallback(~hc & (self.source != HELD), now)  # held: DD, or nominal waiting

    def on_packet(self, mask: BoolArray, pkt: FloatArray, n: IntArray, now0: float) -> None:
        """Mirrors :meth:`dualrate.nodes.Actuator.on_packet` for the runs of ``mask``: the
        period's packets ``pkt`` (``(R, H + 1)``) arrive ``n`` basic periods after the
        period start ``now0``.

        A second packet of the period is refused (``duplicate``: not stored, not applied);
        ``late`` and ``early`` cannot occur, since a lane hands over only the period's own
        packet and one that arrives after its period is lost already (``arrival``).
        """
        tm = self.config.timing
        taken = mask & ~self.arrived
        self.stored_k = np.where(taken, self.k, self.stored_k)
        self.stored_u = np.where(taken[:, None], pkt, self.stored_u)
        apply = taken & ~self.has_cur if self.kind == "dd" else taken
        self.arrived |= apply
        u = pkt[:, 0]
        self.u_cur = np.where(apply, u, self.u_cur)
        self.has_cur |= apply
        if self.kind == "dd":
            now = now0 + n * tm.t
            K, d = pd_gains(self.config, np.asarray(now - now0, dtype=np.float64), (self.R,))
            self.pd_K = np.where(apply, K, self.pd_K)
            self.pd_d = np.where(apply, d, self.pd_d)
        slot = np.minimum(n // self.L, self.N - 1)  # Actuator._slot
        act = pd_action(self.pd_K, self.pd_d, u, np.where(slot == 0, self.u_prev, u))
        self.value = np.where(apply, act, self.value)
        np.copyto(self.source, ACTUAL, where=apply)

    def on_timeout(self, n: int, now: float) -> None:
        """Mirrors :meth:`dualrate.nodes.Actuator.on_timeout`, ``n`` basic periods after the
        period start (DD only)."""
        if self.pd_timeout is None:
            return
        active = ~self.arrived & ~self.has_cur
        est, valid = self._estimate(self.k)
        go = active & valid
        K, d = self.pd_timeout
        self.u_cur = np.where(go, est, self.u_cur)
        self.has_cur |= go
        self.pd_K = np.where(go, K, self.pd_K)
        self.pd_d = np.where(go, d, self.pd_d)
        slot = min(n // self.L, self.N - 1)  # Actuator._slot
        act = pd_action(self.pd_K, self.pd_d, est, self.u_prev if slot == 0 else est)
        self.value = np.where(go, act, self.value)
        np.copyto(self.source, PREDICTED, where=go)
        self._fallback(active & ~valid, now)

    def on_event(self, event: Event, j: int, n: int, now: float) -> None:
        """Mirrors :meth:`dualrate.nodes.Actuator.on_event` for the events every run shares
        (a packet, whose instant differs per run, goes to :meth:`on_packet`)."""
        if event == Event.BEGIN:
            self.begin_period(self.k + 1, now)
        elif event == Event.TICK:
            self.on_tick(j, now)
        elif event == Event.TIMEOUT:
            self.on_timeout(n, now)
        else:
            raise ValueError("event: a PACKET goes to on_packet")
