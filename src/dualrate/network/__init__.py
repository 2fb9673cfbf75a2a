"""Network models: per-link losses, round-trip delay laws, realisations and traces."""

from dualrate.network.model import NetworkModel
from dualrate.network.realisation import TRACE_COLUMNS, Realisation

__all__ = ["TRACE_COLUMNS", "NetworkModel", "Realisation"]
