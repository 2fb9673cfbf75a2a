"""Round-trip delay laws: shifted exponential (2.2), shifted gamma, uniform, constant."""

from dualrate.network.delay.base import DelayLaw
from dualrate.network.delay.constant import Constant
from dualrate.network.delay.shifted_exponential import ShiftedExponential
from dualrate.network.delay.shifted_gamma import ShiftedGamma
from dualrate.network.delay.uniform import Uniform

__all__ = ["Constant", "DelayLaw", "ShiftedExponential", "ShiftedGamma", "Uniform"]
