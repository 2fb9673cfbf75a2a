"""Configuration of the dual-rate controller: timing, gains, horizon and loss handling."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from dualrate.controllers.pd import PD
from dualrate.controllers.pi import PI
from dualrate.controllers.schedule import GainSchedule, LinearSchedule

Fallback = Literal["hold", "zero", "ramp"]
LrLossNoPrediction = Literal["hold-measurement", "skip"]


@dataclass(frozen=True)
class Timing:
    """Periods of the dual-rate loop.

    Attributes
    ----------
    T : float
        Fast (actuation) period, s.
    N : int
        Multiplicity; ``NT`` is the sensor period.
    t : float
        Basic period of the simulator, s; ``t * L = T``.
    """

    T: float
    N: int
    t: float

    def __post_init__(self) -> None:
        if not self.T > 0:
            raise ValueError("T: must be positive")
        if not self.t > 0:
            raise ValueError("t: must be positive")
        if not (isinstance(self.N, int) and self.N >= 1):
            raise ValueError("N: must be a positive integer")
        L = self.T / self.t
        if abs(L - round(L)) > 1e-9 * max(1.0, L) or round(L) < 1:
            raise ValueError("t: T must be a whole multiple of t")

    @property
    def L(self) -> int:
        """Basic periods per fast period."""
        return int(round(self.T / self.t))

    @property
    def NT(self) -> float:
        """Sensor period, s."""
        return self.N * self.T

    @property
    def steps_per_period(self) -> int:
        """Basic periods per sensor period, ``L N``."""
        return self.L * self.N

    def steps(self, seconds: float) -> int:
        """Whole basic periods in ``seconds`` (rounded to the nearest)."""
        return int(round(seconds / self.t))


@dataclass(frozen=True)
class ControllerConfig:
    """Gains, horizon and loss-handling choices of the dual-rate PID.

    Attributes
    ----------
    timing : Timing
        Periods.
    Kp, Td, Ti : float
        Continuous PID gains (3.2b); ``K_PD = Kp``, ``K_PI = 1``. ``Td`` and ``Ti`` in s.
    M : int
        Upper bound of consecutive losses the design rides through.
    H : int or None
        Packet horizon (future PI actions per control packet); ``None`` means ``M``.
    schedule : GainSchedule
        Delay-dependent retuning (the paper's law 4.2 by default).
    tau_mode : float
        Mode of the round-trip delay, s; the DD prediction's first iteration uses it (3.19).
    dd_wait : float or None
        Waiting time of the DD actuator before it declares the control packet lost, s;
        ``None`` means ``T - t`` as in the paper.
    fallback : {"hold", "zero", "ramp"}
        What the actuator does when it has neither a packet nor an estimate.
    ramp_time : float
        Time for the ``"ramp"`` fallback to reach zero, s.
    lr_loss_without_prediction : {"hold-measurement", "skip"}
        A remote with no prediction stage (DD-NP) on a lost measurement: compute the PI
        with the last measurement received, or send nothing.
    predict_nonlinearities : bool
        The prediction stage applies the model's saturation and dead zone.
    """

    timing: Timing
    Kp: float
    Td: float
    Ti: float
    M: int
    H: int | None = None
    schedule: GainSchedule = field(default_factory=LinearSchedule)
    tau_mode: float = 0.0
    dd_wait: float | None = None
    fallback: Fallback = "hold"
    ramp_time: float = 0.5
    lr_loss_without_prediction: LrLossNoPrediction = "hold-measurement"
    predict_nonlinearities: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.M, int) and self.M >= 0):
            raise ValueError("M: must be a non-negative integer")
        if self.H is not None and not (isinstance(self.H, int) and self.H >= 0):
            raise ValueError("H: must be a non-negative integer")
        if not self.Ti > 0:
            raise ValueError("Ti: must be positive")
        if not self.Td >= 0:
            raise ValueError("Td: must be non-negative")
        if self.fallback not in ("hold", "zero", "ramp"):
            raise ValueError("fallback: must be 'hold', 'zero' or 'ramp'")
        if self.lr_loss_without_prediction not in ("hold-measurement", "skip"):
            raise ValueError("lr_loss_without_prediction: must be 'hold-measurement' or 'skip'")
        if not self.tau_mode >= 0:
            raise ValueError("tau_mode: must be non-negative")
        w = self.wait_dd
        if not 0 <= w < self.timing.NT:
            raise ValueError("dd_wait: must be in [0, NT)")

    @property
    def horizon(self) -> int:
        """Effective packet horizon H (defaults to M)."""
        return self.M if self.H is None else self.H

    @property
    def wait_dd(self) -> float:
        """DD loss-detection time ``tau_max`` (s)."""
        return self.timing.T - self.timing.t if self.dd_wait is None else self.dd_wait

    @property
    def pi(self) -> PI:
        """The slow-rate PI law."""
        return PI(self.timing.NT, self.Ti)

    def pd(self, tau: float | None = None) -> PD:
        """The fast PD law; retuned for ``tau`` by the schedule when given (DD)."""
        if tau is None:
            return PD(self.Kp, self.Td, self.timing.T)
        k, td = self.schedule(tau, self.Kp, self.Td)
        return PD(k, td, self.timing.T)
