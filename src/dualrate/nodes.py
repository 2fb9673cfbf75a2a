"""The two nodes of Figure 1 as sans-I/O objects: :class:`RemoteController` and :class:`Actuator`.

They take messages and the current time as arguments and return messages and actions;
they never read a clock, sleep or touch a socket. The scheduler (the simulator or the UDP
runtime) owns the rates: it calls :meth:`Actuator.begin_period` every ``NT``,
:meth:`Actuator.on_tick` at each fast instant ``jT``, :meth:`Actuator.on_packet` when a
control packet arrives and :meth:`Actuator.on_timeout` when the DD waiting time expires.

Examples
--------
>>> from dualrate.config import ControllerConfig, Timing
>>> from dualrate.messages import Measurement
>>> from dualrate.plant import Plant
>>> cfg = ControllerConfig(Timing(T=0.1, N=2, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=3)
>>> model = Plant.from_tf([6.3], [1.0, 17.7, 0.0])
>>> remote = RemoteController(cfg, model, "di", reference=lambda t: 0.01)
>>> act = Actuator(cfg, "di")
>>> pkt = remote.on_measurement(Measurement(k=0, y=0.0, x=(0.0, 0.0)))
>>> len(pkt.u_pi)
4
>>> act.begin_period(0, now=0.0).source
'fallback'
>>> a = act.on_packet(pkt, now=0.05)
>>> (a.source, round(a.value, 4))
('actual', 0.132)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from dualrate.config import ControllerConfig
from dualrate.messages import ControlPacket, Measurement
from dualrate.plant import Plant
from dualrate.prediction import PDKind, Prediction, Predictor

Source = Literal["actual", "predicted", "held", "fallback"]


@dataclass(frozen=True)
class Action:
    """An actuation: apply ``value`` (c.a.u.) from now on; ``source`` says where it came from."""

    value: float
    source: Source


class RemoteController:
    """Slow-rate PI + prediction stage + packet generator, for one plant.

    Parameters
    ----------
    config : ControllerConfig
        Gains, timing and horizon.
    model : Plant
        The model used by the prediction stage.
    kind : {"di", "dd"}
        The actuator's PD kind, which selects the predicted pattern.
    reference : callable
        ``r(t)``; the PI samples it at ``k NT`` and the prediction at ``(k+i) NT``.
    prediction : bool
        ``False`` gives a packet with the current action only (DD-NP).
    plant_id : int
        Identifier copied into the control packets.
    predictor : Predictor or None
        A prebuilt prediction stage for ``(config, model, kind)`` to share between many
        controllers (it keeps no per-plant state); ``None`` builds one.
    """

    def __init__(
        self,
        config: ControllerConfig,
        model: Plant,
        kind: PDKind,
        reference: Callable[[float], float],
        *,
        prediction: bool = True,
        plant_id: int = 0,
        predictor: Predictor | None = None,
    ) -> None:
        self.config = config
        self.kind = kind
        self.reference = reference
        self.prediction = prediction and config.horizon > 0
        self.plant_id = plant_id
        self._pi = config.pi
        if self.prediction and predictor is None:
            predictor = Predictor(config, model, kind)
        self._predictor = predictor if self.prediction else None
        self._u_prev = 0.0
        self._e_prev = 0.0
        self._last_y: float | None = None
        self._last: Prediction | None = None

    @property
    def last_prediction(self) -> Prediction | None:
        """The prediction made at the last period handled."""
        return self._last

    def on_measurement(self, m: Measurement, now: float = 0.0) -> ControlPacket:
        """Answer a measurement that arrived (``d^lr_k = 1``)."""
        return self._step(m.k, m.y, m.x, m.u_last, measured=True)

    def on_timeout(self, k: int, now: float = 0.0) -> ControlPacket | None:
        """The measurement of period k did not arrive within the waiting time (``d^lr_k = 0``).

        With a prediction stage the packet is built from the previous prediction's
        estimates of state, output and PI action. Without one the configured choice
        applies: reuse the last measurement, or send nothing (``None``).
        """
        est = self._last.at(k) if self._last is not None else None
        if est is not None:
            _, y, x, u_held = est
            return self._step(k, y, x, u_held, measured=False)
        if self.config.lr_loss_without_prediction == "skip" or self._last_y is None:
            return None
        return self._step(k, self._last_y, (), 0.0, measured=False)

    def _step(
        self, k: int, y: float, x: tuple[float, ...], u_held: float, measured: bool
    ) -> ControlPacket:
        NT = self.config.timing.NT
        r = self.reference(k * NT)
        u = self._pi.update(self._u_prev, self._e_prev, r, y)
        e = r - y
        u_pi: tuple[float, ...] = (u,)
        if self._predictor is not None:
            refs = [self.reference((k + i) * NT) for i in range(self.config.horizon + 1)]
            self._last = self._predictor.predict(
                k=k, x=x, y=y, u_pi=u, u_pi_prev=self._u_prev, e=e, references=refs, u_held=u_held
            )
            u_pi = u_pi + self._last.u_pi
        if measured:
            self._last_y = y
        self._u_prev, self._e_prev = u, e
        return ControlPacket(k=k, u_pi=u_pi, measured=measured, plant_id=self.plant_id)


class Actuator:
    """Packet buffer + rate converter + fast PD + actuation pattern (the local side).

    Parameters
    ----------
    config : ControllerConfig
        Gains, timing, horizon, schedule and fallback.
    kind : {"di", "dd"}
        ``"di"``: delay-independent PD (3.11-3.13, 3.16-3.17), estimates from the period
        start and actual actions from the arrival. ``"dd"``: delay-dependent PD with gain
        schedule (3.8-3.10, 3.14-3.15), the previous action held until the arrival (or until
        ``dd_wait`` on a loss) and the N actions retuned for the delay.
    """

    def __init__(self, config: ControllerConfig, kind: PDKind) -> None:
        if kind not in ("di", "dd"):
            raise ValueError("kind: must be 'di' or 'dd'")
        self.config = config
        self.kind = kind
        self._pd = config.pd()
        self.stored: ControlPacket | None = None
        self.value = 0.0
        self.k = -1
        self._start = 0.0
        self._u_prev = 0.0  # PI value the rate converter used in the previous period
        self._u_cur: float | None = None  # PI value of the current period (actual or estimate)
        self._period_pd = self._pd
        self._arrived = False
        self.source: Source = "fallback"
        self._fallback_from = 0.0
        self._fallback_at = 0.0

    @property
    def timeout(self) -> float | None:
        """Delay after the period start at which a DD actuator declares the packet lost."""
        return self.config.wait_dd if self.kind == "dd" else None

    @property
    def arrived(self) -> bool:
        """Whether the current period's control packet has been applied."""
        return self._arrived

    def _slot(self, now: float) -> int:
        tm = self.config.timing
        j = int((now - self._start) / tm.T + 1e-9)
        return min(max(j, 0), tm.N - 1)

    def _set(self, value: float, source: Source) -> Action:
        self.value = value
        self.source = source
        return Action(value, source)

    def _fallback(self, now: float) -> Action:
        mode = self.config.fallback
        if self.source != "fallback":
            self._fallback_from, self._fallback_at = self.value, now
        if mode == "zero":
            return self._set(0.0, "fallback")
        if mode == "ramp":
            frac = max(0.0, 1.0 - (now - self._fallback_at) / self.config.ramp_time)
            return self._set(self._fallback_from * frac, "fallback")
        return self._set(self.value, "fallback")

    def _estimate(self, k: int) -> float | None:
        if self.stored is None:
            return None
        i = k - self.stored.k
        return self.stored.estimate(k) if i >= 1 else None

    def prime(self, pkt: ControlPacket) -> None:
        """Start from a loop at rest that last received ``pkt`` (its period precedes the first)."""
        self.stored = pkt
        self.k = pkt.k
        self._u_cur = pkt.u_pi[0]
        self.source = "actual"

    def begin_period(self, k: int, now: float) -> Action:
        """Start of sensor period k at ``now``; returns the action from ``k NT``."""
        if self._u_cur is not None:
            self._u_prev = self._u_cur
        self.k, self._start, self._arrived = k, now, False
        self._period_pd = self._pd
        self._u_cur = None
        if self.kind == "dd":
            if self.source == "fallback" and self.stored is None:
                return self._fallback(now)
            return self._set(self.value, "held")
        est = self._estimate(k)
        if est is None:
            return self._fallback(now)
        self._u_cur = est
        return self._set(self._pd.slot(0, est, self._u_prev), "predicted")

    def on_packet(self, pkt: ControlPacket, now: float) -> Action | None:
        """A control packet arrives at ``now``; returns the action to apply at once, if any.

        A packet for an earlier period is only stored (its estimates may serve later);
        one for the current period is applied as actual, from the current fast slot.
        """
        if self.stored is None or pkt.k >= self.stored.k:
            self.stored = pkt
        if pkt.k != self.k or self._arrived:
            return None
        if self.kind == "dd" and self._u_cur is not None:
            return None  # DD already declared the loss and applies its estimates
        self._arrived = True
        u = pkt.u_pi[0]
        self._u_cur = u
        if self.kind == "dd":
            self._period_pd = self.config.pd(now - self._start)
        return self._set(self._period_pd.slot(self._slot(now), u, self._u_prev), "actual")

    def on_timeout(self, now: float) -> Action | None:
        """DD only: the waiting time expired with no packet; apply retuned estimates."""
        if self.kind != "dd" or self._arrived or self._u_cur is not None:
            return None
        est = self._estimate(self.k)
        if est is None:
            return self._fallback(now)
        self._u_cur = est
        self._period_pd = self.config.pd(self.config.wait_dd)
        return self._set(self._period_pd.slot(self._slot(now), est, self._u_prev), "predicted")

    def on_tick(self, j: int, now: float) -> Action:
        """Fast instant ``j T`` of the period (``j = 1..N-1``)."""
        if self._u_cur is None:
            if self.kind == "dd" and self.source == "held":
                return self._set(self.value, "held")
            return self._fallback(now)
        src: Source = "actual" if self._arrived else "predicted"
        return self._set(self._period_pd.slot(j, self._u_cur, self._u_prev), src)
