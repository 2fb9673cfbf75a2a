"""Controllers of the dual-rate PID: slow PI, rate converter, fast PD, gain schedules."""

from dualrate.controllers.pd import PD, fast_actions
from dualrate.controllers.pi import PI
from dualrate.controllers.rate_converter import hold
from dualrate.controllers.schedule import ConstantSchedule, GainSchedule, LinearSchedule

__all__ = ["PD", "PI", "ConstantSchedule", "GainSchedule", "LinearSchedule", "fast_actions", "hold"]
