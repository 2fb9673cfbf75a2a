"""Simulation engines."""

from dualrate.simulate.reference import System, simulate
from dualrate.simulate.result import SimulationResult

__all__ = ["SimulationResult", "System", "simulate"]
