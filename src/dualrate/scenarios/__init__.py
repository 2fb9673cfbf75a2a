"""Scenarios: TOML files that hold every parameter a run depends on.

Built-in scenarios are ``paper`` (section 4, the simulation) and ``experiment``
(section 5). Unknown keys are rejected with the file and the key named.

>>> sc = load_scenario("paper")
>>> sc.config.timing.NT, sc.config.horizon
(0.2, 3)
"""

from dualrate.scenarios.loader import Scenario, builtin_names, load_scenario

__all__ = ["Scenario", "builtin_names", "load_scenario"]
