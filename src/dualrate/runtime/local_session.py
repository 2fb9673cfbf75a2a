"""The local side of one control loop as a sans-I/O session: datagrams and timers in, actions out.

:class:`LocalSession` holds the sensor's and the actuator's logic of the UDP runtime. It
takes the datagrams that arrived (:meth:`~LocalSession.receive_datagram`) and the period's
events when they are due (:meth:`~LocalSession.handle_timer`, the events of
:class:`~dualrate.nodes.PeriodSchedule`), and returns the actions to apply and the datagrams
to send (:meth:`~LocalSession.datagrams_to_send`); :meth:`~LocalSession.get_timer` says when
the next event is due. It never reads a clock, sleeps, or touches a socket or the plant:
time is an argument (scenario seconds) and the plant's reading is handed in
(:meth:`~LocalSession.measure`). The session reads it with the scenario's sensor
(:meth:`Sensor.sample <dualrate.sensing.Sensor.sample>`, the draw of period k from
:func:`~dualrate.sensing.sensor_noise` of the run's seed), as the simulator does: with output
sensing the measurement carries the measured position only, and the pieces of what the
actuator applied over the previous period (:func:`~dualrate.estimation.applied_pieces`), for
the remote's state estimator. The socket adapter
(:class:`~dualrate.runtime.local.LocalNode`) does the I/O; the tests pass datagrams between
sessions in memory.

Every datagram passes the black channel (:class:`~dualrate.runtime.blackchannel.BlackChannel`:
tag, direction, plant id, session, anti-replay window) and then the actuator's own rule
(:meth:`~dualrate.nodes.Actuator.on_packet`): a control packet for a period other than the
current one is refused, ``late`` when older (unacceptable delay, the predictions go on) or
``early`` when newer. When the actuator has neither a packet nor an estimate (more than H
control packets missing in a row) it goes to the configured fallback; entering and leaving
it is logged with k and the mode.

Each measurement carries the loop's fingerprint (:mod:`~dualrate.runtime.fingerprint`). A
refusal from the remote (:mod:`~dualrate.runtime.refusals`) ends the run at once, with
:attr:`~LocalSession.refusal` naming the cause: the field that differs, an owned plant id,
or (only while no valid control packet has arrived) the remote's notice that one of our
measurements arrived intact and failed its authentication: another key.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> from dualrate.strategies import get
>>> sc = load_scenario("experiment")
>>> s = LocalSession(sc.system(), get("di-p"), None, duration=0.4, session_id=1)
>>> s.get_timer()
0.0
>>> step = s.handle_timer(0.0)
>>> (step.event.name, step.action.source)
('BEGIN', 'predicted')
>>> s.measure(0.001, (0.001, 0.0))
>>> from dualrate.runtime.protocol import decode
>>> [(m.k, m.y) for m in (decode(d, None) for d in s.datagrams_to_send(0.0))]
[(0, 0.001)]
>>> s.get_timer()
0.1
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace

from dualrate.config import ControllerConfig
from dualrate.estimation import Piece, applied_pieces
from dualrate.messages import ControlPacket
from dualrate.nodes import Action, Actuator, RemoteController, start_at_rest
from dualrate.period import Event, Refused
from dualrate.runtime import protocol as P
from dualrate.runtime.blackchannel import BlackChannel, Rejected
from dualrate.runtime.fingerprint import Fingerprint
from dualrate.runtime.protocol import CONTROL, MAX_PIECE_N, MAX_PIECES, Datagram, encode
from dualrate.runtime.records import PeriodRecord
from dualrate.runtime.refusals import AUTH_REASONS, AuthWatch, refusal_reason
from dualrate.sensing import sensor_noise
from dualrate.strategies import Strategy
from dualrate.system import System


@dataclass(frozen=True)
class Step:
    """What a timer event of :class:`LocalSession` asks of the adapter.

    Attributes
    ----------
    event : Event
        The period event handled. At ``BEGIN`` the adapter samples the plant after applying
        the action and hands the reading to :meth:`LocalSession.measure`.
    action : Action or None
        The action to apply from now on (``None``: keep the current one).
    """

    event: Event
    action: Action | None


def whole_periods(config: ControllerConfig, duration: float) -> int:
    """Sensor periods a run of ``duration`` scenario seconds lasts (whole, at least one).

    >>> from dualrate.config import ControllerConfig, Timing
    >>> cfg = ControllerConfig(Timing(T=0.1, N=2, t=0.001), Kp=12.0, Td=0.01, Ti=3.5, M=3)
    >>> whole_periods(cfg, 1.0), whole_periods(cfg, 0.05)
    (5, 1)
    """
    tm = config.timing
    return max(1, math.ceil(tm.steps(duration) / tm.steps_per_period - 1e-9))


class LocalSession:
    """Sensor + actuator of one control loop over datagrams, for ``duration`` s (sans-I/O).

    Parameters
    ----------
    system : System
        Controller (timing, gains, horizon, fallback), model, reference (logged beside
        ``y``) and sensor. The model serves only the packet of the loop at rest that primes
        the actuator, built by :meth:`RemoteController.for_system
        <dualrate.nodes.RemoteController.for_system>` exactly as the simulator does.
    strategy : Strategy
        Selects the actuator's PD kind (and whether the rest packet carries estimates).
    key : bytes or None
        Link key (``None``: insecure).
    duration : float
        Scenario seconds to run (whole sensor periods, :func:`whole_periods`).
    session_id : int
        This process's session id
        (:func:`~dualrate.runtime.blackchannel.new_session`).
    plant_id : int
        This loop's plant id.
    rest : (float, tuple of float)
        The plant's output and state at rest before t = 0 (zeros by default).
    seed : int or None
        The run's seed: the sensor's draw of period k is ``sensor_noise(seed, periods)[k]``
        (the simulator's with the same seed). Required when the sensor has noise; ``None``
        reads the draws as zeros.
    log : callable or None
        Receives one line when the actuator enters or leaves its fallback.

    Attributes
    ----------
    records : list of PeriodRecord
        The sensor periods closed so far.
    applied : Counter
        Actions returned, by source.
    fallbacks : list of (int, str)
        ``(k, "enter" | "leave")`` of every change of the fallback state.
    recv_rl : int
        Control packets taken by the actuator.
    refusal : dict or None
        Why the remote ended the run: ``{"k": the refused measurement's period, "arrived_k":
        the period the refusal arrived in, "reason": one line}``; ``None`` otherwise.
    """

    def __init__(
        self,
        system: System,
        strategy: Strategy,
        key: bytes | None,
        *,
        duration: float,
        session_id: int,
        plant_id: int = 0,
        rest: tuple[float, tuple[float, ...] | None] = (0.0, None),
        seed: int | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError("duration: must be positive")
        config = system.config
        self.config = config
        self.strategy = strategy
        self.reference = system.reference
        self.sensor = system.sensor
        self.key = key
        self.plant_id = plant_id
        self.session_id = session_id
        self.periods = whole_periods(config, duration)
        self.channel = BlackChannel(key, CONTROL, plant_id=plant_id, own_session=session_id)
        self.fingerprint = Fingerprint.of(system, strategy)
        self._digest = self.fingerprint.digest
        self.actuator = Actuator(config, strategy.kind)
        primer = RemoteController.for_system(system, strategy)
        self._estimates = primer.estimates  # the remote needs the applied pieces
        if self._estimates:
            _check_pieces_fit(config)
        if system.sensor.noise_std > 0 and seed is None:
            raise ValueError("seed: required when the sensor has noise")
        self._noise = (
            None if system.sensor.exact or seed is None else sensor_noise(seed, self.periods)
        )
        start_at_rest(primer, self.actuator, y=rest[0], x=rest[1])
        schedule = self.actuator.schedule
        self._events = [(schedule.seconds(n), ev, j, n) for n, ev, j in schedule.events]
        self._pieces: list[Piece] = [(0, self.actuator.value)]  # the current period's actions
        self._prev_pieces: tuple[Piece, ...] = ()  # what the next measurement carries
        self._log = log
        self._k = 0  # period of the next event
        self._i = 0  # index of the next event in the period
        self._closed = False
        self._seq = 0
        self._u_last = 0.0
        self._outbox: list[Datagram] = []
        self._cur: PeriodRecord | None = None
        self._in_fallback = False
        self.records: list[PeriodRecord] = []
        self.applied: Counter[str] = Counter()
        self.fallbacks: list[tuple[int, str]] = []
        self.recv_rl = 0
        self.refusal: dict[str, object] | None = None
        self._auth = AuthWatch(session_id)

    # -- time ----------------------------------------------------------------------------
    def get_timer(self) -> float | None:
        """Scenario time of the next event: a period event, then the end of the last period;
        ``None`` once the run is over."""
        if self._closed:
            return None
        if self._k >= self.periods:
            return self.periods * self.config.timing.NT
        return self._k * self.config.timing.NT + self._events[self._i][0]

    def handle_timer(self, now: float) -> Step | None:
        """Handle the event :meth:`get_timer` announced; the adapter calls it at or after
        that time, ``now`` (scenario s, the time the action is applied).

        The actuator gets the event's own time (as in the simulator); ``now`` dates the
        fallback's log line. Returns ``None`` at the end of the run (the last period is
        closed).
        """
        if self._closed:
            return None
        if self._k >= self.periods:
            self.close()
            return None
        offset, ev, j, n = self._events[self._i]
        t0 = self._k * self.config.timing.NT
        u_last = self.actuator.value
        if ev == Event.BEGIN:
            self._close_period()
            self._prev_pieces = applied_pieces(self._pieces)
            self._pieces = [(0, u_last)]
        a = self.actuator.on_event(ev, j, t0 + offset)
        action = self._count(a, now, n) if isinstance(a, Action) else None
        if ev == Event.BEGIN:
            self._cur = PeriodRecord(k=self._k, t=t0, r=float(self.reference(t0)))
            self._u_last = u_last
        self._i += 1
        if self._i == len(self._events):
            self._k, self._i = self._k + 1, 0
        return Step(ev, action)

    def close(self) -> None:
        """End the run now (a stop): close the current period."""
        self._close_period()
        self._closed = True

    # -- datagrams -------------------------------------------------------------------------
    def measure(self, y: float, x: tuple[float, ...]) -> None:
        """The plant's output ``y`` and state ``x`` sampled at the period start (after its
        action): read by the sensor, recorded, and the measurement queued for
        :meth:`datagrams_to_send`."""
        cur = self._cur
        if cur is None:
            raise ValueError("measure: no period has begun")
        z = 0.0 if self._noise is None else float(self._noise[cur.k])
        y, x = self.sensor.sample(y, x, z)
        cur.y = y
        self._outbox.append(
            Datagram.measurement(
                plant_id=self.plant_id,
                session=self.session_id,
                seq=self._seq,
                k=cur.k,
                sent_at=0.0,
                y=y,
                x=x,
                u_last=self._u_last,
                applied=self._prev_pieces if self._estimates else (),
                fingerprint=self._digest,
            )
        )
        self._seq = (self._seq + 1) & 0xFFFFFFFF

    def datagrams_to_send(self, now: float) -> list[bytes]:
        """The queued datagrams, encoded with ``sent_at = now``; the queue is emptied."""
        out = [encode(replace(d, sent_at=now), self.key) for d in self._outbox]
        self._outbox.clear()
        for data in out:
            self._auth.sent(data)
        return out

    def receive_datagram(self, data: bytes, now: float) -> Action | None:
        """A datagram arrived at ``now`` (scenario s); returns the action to apply at once."""
        try:
            d = self.channel.accept(data)
        except Rejected as exc:
            if exc.reason in AUTH_REASONS:
                self._stop(self._auth.failure(data))
            return None
        if d.refusal is not None:
            if d.refusal.reason == P.REFUSE_AUTH:  # unauthenticated (we hold no key)
                self._stop(self._auth.notice(d.k, d.refusal.count, d.refusal.fields))
            else:
                why = refusal_reason(d.refusal, self.fingerprint, self.plant_id)
                self._stop(None if why is None else (d.k, why), authenticated=True)
            return None
        pkt = ControlPacket(k=d.k, u_pi=d.u_pi, measured=d.measured, plant_id=d.plant_id)
        a = self.actuator.on_packet(pkt, now)
        if isinstance(a, Refused):
            # Not this period's packet (the actuator's rule): an older one is unacceptable
            # delay (the predictions go on), a newer one cannot come from a remote in step.
            self.channel.revoke(a.reason)
            return None
        self.recv_rl += 1
        cur = self._cur
        if cur is not None and d.k == cur.k and cur.rl_lost:
            cur.rl_lost = False
            cur.tau = now - cur.t
            cur.lr_lost = not d.measured
        if a is None:
            return None
        tm = self.config.timing
        n = tm.steps(now - self.actuator.k * tm.NT)
        return self._count(a, now, min(n, tm.steps_per_period - 1))

    # -- refusals ---------------------------------------------------------------------------
    def _stop(self, verdict: tuple[int, str] | None, *, authenticated: bool = False) -> None:
        """End the run on ``(k, reason)``: at once for an authenticated refusal, on a failed
        authentication only while no valid control packet has arrived."""
        if verdict is None or self.refusal is not None:
            return
        if authenticated or self.recv_rl == 0:
            now_k = self._k if self._cur is None else self._cur.k  # the period in progress
            self.refusal = {"k": verdict[0], "arrived_k": now_k, "reason": verdict[1]}
            self.close()

    # -- bookkeeping -----------------------------------------------------------------------
    def _count(self, a: Action, now: float, n: int) -> Action:
        """Log an action applied ``n`` basic periods after the period start (for the next
        measurement's pieces), count it by source and log the changes of the fallback
        state. An action is never dated before the one it followed: a late local can take a
        datagram dated past the next tick before that tick, whose action then reaches the
        plant second (at the packet's instant, where it is the last)."""
        self._pieces.append((max(n, self._pieces[-1][0]), a.value))
        self.applied[a.source] += 1
        fb = a.source == "fallback"
        if fb != self._in_fallback:
            self._in_fallback = fb
            k, mode = self.actuator.k, self.config.fallback
            self.fallbacks.append((k, "enter" if fb else "leave"))
            if self._log is not None:
                if fb:
                    why = (
                        f"more than H={self.config.horizon} control packets missing"
                        if self.strategy.prediction
                        else f"strategy {self.strategy.name} carries no estimates"
                    )
                    self._log(
                        f"dualrate local: k={k} t={now:.3f}: fallback '{mode}' "
                        f"(no control packet or estimate: {why})"
                    )
                else:
                    self._log(
                        f"dualrate local: k={k} t={now:.3f}: leaves fallback '{mode}' "
                        f"(source {a.source})"
                    )
        return a

    def _close_period(self) -> None:
        if self._cur is not None:
            self._cur.source = self.actuator.source
            self.records.append(self._cur)
            self._cur = None


def _check_pieces_fit(config: ControllerConfig) -> None:
    """A period's pieces fit the measurement datagram: at most ``N + 2`` of them, and every
    ``n`` below ``L N`` within its uint16."""
    tm = config.timing
    if tm.N + 2 > MAX_PIECES:
        raise ValueError(f"N: output sensing carries at most {MAX_PIECES} pieces, N <= 30")
    if tm.steps_per_period - 1 > MAX_PIECE_N:
        raise ValueError(f"L: output sensing needs L N <= {MAX_PIECE_N + 1}")
