"""Gain schedules for the delay-dependent PD: ``(K_PD^tau, T_d^tau)`` as functions of tau.

The paper's law (4.2) is ``K_PD^tau = -50 tau + K_PD``, ``T_d^tau = 0.5 tau + T_d``.

>>> LinearSchedule(kp_per_s=-50.0, td_per_s=0.5)(0.04, 12.0, 0.01)
(10.0, 0.03)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


class GainSchedule(Protocol):
    """Maps a round-trip delay tau (s) and the base gains to the retuned gains."""

    def __call__(self, tau: float, Kp: float, Td: float) -> tuple[float, float]: ...


@dataclass(frozen=True)
class LinearSchedule:
    """``K^tau = Kp + kp_per_s tau``, ``Td^tau = Td + td_per_s tau`` (law 4.2).

    Attributes
    ----------
    kp_per_s : float
        Slope of the proportional gain, 1/s.
    td_per_s : float
        Slope of the derivative time, s/s.
    """

    kp_per_s: float = -50.0
    td_per_s: float = 0.5

    def __call__(self, tau: float, Kp: float, Td: float) -> tuple[float, float]:
        return Kp + self.kp_per_s * tau, Td + self.td_per_s * tau


@dataclass(frozen=True)
class ConstantSchedule:
    """No retuning: the base gains whatever the delay."""

    def __call__(self, tau: float, Kp: float, Td: float) -> tuple[float, float]:
        return Kp, Td
