"""Per-link loss models."""

from dualrate.network.loss.base import LossModel, cap_runs
from dualrate.network.loss.bernoulli import Bernoulli

__all__ = ["Bernoulli", "LossModel", "cap_runs"]
