"""The two nodes of Figure 1 as sans-I/O objects: :class:`RemoteController` and :class:`Actuator`.

They take messages and the current time as arguments and return messages and actions;
they never read a clock, sleep or touch a socket. The rules of one sensor period live in
the nodes and :mod:`dualrate.period`, nowhere else: :class:`~dualrate.period.PeriodSchedule`
gives the events of a period in time order, :func:`start_at_rest` primes both nodes for a
loop at rest before its first period, and :meth:`Actuator.on_packet` refuses a packet that
is not for the current period (:class:`~dualrate.period.Refused`). A driver (the reference
simulator, the batch engine, the UDP runtime) only says *when*: it walks the schedule and
hands each event to :meth:`Actuator.on_event`.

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
>>> act.on_packet(pkt, now=0.06)
Refused(reason='duplicate')
>>> [(n, e.name, j) for n, e, j in act.schedule.events]
[(0, 'BEGIN', 0), (100, 'TICK', 1)]
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from dualrate.config import ControllerConfig
from dualrate.controllers.pd import PDKind
from dualrate.estimation import StateEstimator
from dualrate.messages import ControlPacket, Measurement
from dualrate.period import Event, PeriodSchedule, Refused
from dualrate.plant import Plant
from dualrate.prediction import Prediction, Predictor
from dualrate.references import PeriodSamples
from dualrate.strategies import Strategy
from dualrate.system import System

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
    estimator : StateEstimator or None
        The state estimator when the measurements carry the position only (with a
        prediction stage): each measurement's state is estimated from its position and the
        input applied over the previous period, a lost one runs the estimator's predict step
        from the prediction's estimate, and the PI and the prediction reset (3.18) use the
        estimate. ``None``: the measurement's own state.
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
        estimator: StateEstimator | None = None,
    ) -> None:
        self.config = config
        self.kind = kind
        self.reference = reference
        self._references = PeriodSamples(config.timing.NT)
        self.prediction = prediction and config.horizon > 0
        self.plant_id = plant_id
        self._order = model.order
        self._pi = config.pi
        if self.prediction and predictor is None:
            predictor = Predictor(config, model, kind)
        self._predictor = predictor if self.prediction else None
        self._estimator = estimator
        self._C = model.discretise(config.timing.NT).C[0]
        self._u_prev = 0.0
        self._e_prev = 0.0
        self._last_y: float | None = None
        self._last: Prediction | None = None

    @property
    def estimator(self) -> StateEstimator | None:
        """The state estimator, when the measurements carry the position only."""
        return self._estimator

    @property
    def estimates(self) -> bool:
        """Whether this remote estimates the state (its measurements need ``applied``)."""
        return self._estimator is not None

    @property
    def last_prediction(self) -> Prediction | None:
        """The prediction made at the last period handled."""
        return self._last

    def start_at_rest(
        self, k: int = 0, y: float = 0.0, x: tuple[float, ...] | None = None
    ) -> ControlPacket:
        """The loop is at rest before period ``k``: handle the measurement of period ``k-1``
        (output ``y``, state ``x``, zeros by default) and return its packet, which the
        actuator starts from (:meth:`Actuator.start_at_rest`)."""
        if x is None:
            x = (0.0,) * self._order
        if self._estimator is not None:
            self._estimator.reset(x)
        return self._step(k - 1, y, x, 0.0, measured=True)

    @classmethod
    def for_system(
        cls,
        system: System,
        strategy: Strategy,
        *,
        plant_id: int = 0,
        predictor: Predictor | None = None,
    ) -> RemoteController:
        """The remote of ``strategy`` for ``system``, with the estimator its sensor needs;
        every driver builds its remote this way."""
        return cls(
            system.config,
            system.model,
            strategy.kind,
            system.reference,
            prediction=strategy.prediction,
            plant_id=plant_id,
            predictor=predictor,
            estimator=system.new_estimator(strategy.prediction),
        )

    def on_measurement(self, m: Measurement, now: float = 0.0) -> ControlPacket:
        """Answer a measurement that arrived (``d^lr_k = 1``)."""
        if self._estimator is not None:
            x_hat = self._estimator.update(m.y, m.applied)
            y_hat = float(self._C @ x_hat)
            return self._step(m.k, y_hat, tuple(float(v) for v in x_hat), m.u_last, True)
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
            if self._estimator is not None:
                self._estimator.predict_only(prior=x)
            return self._step(k, y, x, u_held, measured=False)
        if self.config.lr_loss_without_prediction == "skip" or self._last_y is None:
            return None
        return self._step(k, self._last_y, (), 0.0, measured=False)

    def _step(
        self, k: int, y: float, x: tuple[float, ...], u_held: float, measured: bool
    ) -> ControlPacket:
        predictor = self._predictor
        refs = self._references.window(
            self.reference, k, 1 if predictor is None else self.config.horizon + 1
        )
        r = refs[0]
        u = self._pi.update(self._u_prev, self._e_prev, r, y)
        e = r - y
        u_pi: tuple[float, ...] = (u,)
        if predictor is not None:
            self._last = predictor.predict(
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

    @property
    def schedule(self) -> PeriodSchedule:
        """The events of one sensor period for this actuator."""
        return PeriodSchedule.of(self.config.timing, self.timeout)

    def start_at_rest(self, pkt: ControlPacket) -> None:
        """Start from a loop at rest that last received ``pkt`` (its period precedes the
        first); ``pkt`` comes from :meth:`RemoteController.start_at_rest`."""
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
            if self._waits_for_packet(k):
                return self._set(self.value, "held")
            return self._fallback(now)
        self._u_cur = est
        return self._set(self._pd.slot(0, est, self._u_prev), "predicted")

    def _waits_for_packet(self, k: int) -> bool:
        """DI with packets that carry no estimates (a strategy without prediction: nominal):
        the previous period's packet arrived, so the period holds its last action until its
        own packet comes (over a network it cannot come at ``k NT``); nothing is missing yet.
        A period that ends without its packet is a missing packet: the next one starts in
        the fallback."""
        s = self.stored
        return s is not None and s.horizon == 0 and s.k == k - 1

    def on_packet(self, pkt: ControlPacket, now: float) -> Action | Refused | None:
        """A control packet arrives at ``now``.

        Only the current period's packet is taken (the simulator's semantics: a packet that
        arrives after its period is lost); any other is refused as ``late`` or ``early``, and
        a second one for the period as ``duplicate``, none of them stored. The taken packet is
        stored (its estimates serve the next periods if their packets are lost) and, unless a
        DD actuator already declared it lost at its waiting time, applied as actual from the
        current fast slot: the action is returned. ``None``: taken and stored, no new action.
        """
        if pkt.k != self.k:
            return Refused("late" if pkt.k < self.k else "early")
        if self._arrived:
            return Refused("duplicate")
        self.stored = pkt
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
            if self.source == "held":  # DD before its waiting time; nominal all period
                return self._set(self.value, "held")
            return self._fallback(now)
        src: Source = "actual" if self._arrived else "predicted"
        return self._set(self._period_pd.slot(j, self._u_cur, self._u_prev), src)

    def on_event(
        self, event: Event, j: int, now: float, packet: ControlPacket | None = None
    ) -> Action | Refused | None:
        """Hand one event of :class:`PeriodSchedule` to its method (``packet`` for
        ``PACKET``; ``j`` is the fast slot of a ``TICK``); returns what that method does."""
        if event == Event.BEGIN:
            return self.begin_period(self.k + 1, now)
        if event == Event.TICK:
            return self.on_tick(j, now)
        if event == Event.PACKET:
            if packet is None:
                raise ValueError("packet: required for a PACKET event")
            return self.on_packet(packet, now)
        return self.on_timeout(now)


def start_at_rest(
    remote: RemoteController,
    actuator: Actuator,
    *,
    k: int = 0,
    y: float = 0.0,
    x: tuple[float, ...] | None = None,
) -> None:
    """Prime both nodes for a loop at rest before period ``k`` (the paper's start-up).

    The remote handles the measurement of period ``k-1`` (output ``y``, state ``x``) and the
    actuator holds the packet it answers, as if that packet had just been applied.
    """
    actuator.start_at_rest(remote.start_at_rest(k, y, x))
