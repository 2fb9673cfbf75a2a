"""A scenario: every parameter a run depends on, as read from a TOML file."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from dualrate.config import ControllerConfig
from dualrate.estimation import EstimatorConfig
from dualrate.network.model import NetworkModel
from dualrate.network.realisation import Realisation
from dualrate.plant import Plant
from dualrate.references import FilteredSteps, Sinusoid, Table
from dualrate.scenarios.plant_io import PlantIOConfig
from dualrate.sensing import Sensor, sensor_noise
from dualrate.system import System

Reference = FilteredSteps | Sinusoid | Table


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file.

    Attributes
    ----------
    name, description : str
    source : str
        File it came from.
    duration : float
        Default duration, s.
    seed : int
        Default network seed.
    config : ControllerConfig
    model : Plant
        The model: controller design and prediction.
    mismatch : tuple of float
        ``(q, r)`` percent decrements of K and tau of the real plant against the model.
    network : NetworkModel
    reference : callable
    choices : dict
        The free-text notes of the file's ``[choices]`` table: what the paper leaves open.
    reference_y : callable or None
        Optional ``[reference_y]``: the reference of a second axis (Figure 12's Y axis),
        driven through the same model and network; ``None`` when the file has none.
    sensor : Sensor
        ``[sensor]``: what the local side measures and how well (default: the exact state).
    estimator : EstimatorConfig or None
        ``[estimator]``: the remote's state estimator for output-only sensing.
    plant_io : PlantIOConfig
        ``[plant_io]``: how the local side reaches the plant (default: simulated inside it).
    axes_network : str
        ``[axes] network``: whether the two axes of a ``[reference_y]`` scenario share one
        network over UDP (``"shared"``: the same losses and delays) or not
        (``"independent"``, the default); see :mod:`dualrate.scenarios.axes`.
    """

    name: str
    description: str
    source: str
    duration: float
    seed: int
    config: ControllerConfig
    model: Plant
    mismatch: tuple[float, float]
    network: NetworkModel
    reference: Reference
    choices: dict[str, str] = field(default_factory=dict)
    reference_y: Reference | None = None
    sensor: Sensor = field(default_factory=Sensor)
    estimator: EstimatorConfig | None = None
    plant_io: PlantIOConfig = field(default_factory=PlantIOConfig)
    axes_network: str = "independent"

    def plant(self, q: float | None = None, r: float | None = None) -> Plant:
        """The real plant, with the scenario's mismatch unless ``q``/``r`` are given."""
        q = self.mismatch[0] if q is None else q
        r = self.mismatch[1] if r is None else r
        return self.model.with_mismatch(q, r) if (q or r) else self.model

    def system(
        self,
        *,
        q: float | None = None,
        r: float | None = None,
        reference: Reference | None = None,
        config: ControllerConfig | None = None,
    ) -> System:
        """The :class:`System` to simulate."""
        return System(
            config or self.config,
            self.plant(q, r),
            self.model,
            reference or self.reference,
            self.sensor,
            self.estimator,
        )

    def n_periods(self, duration: float | None = None) -> int:
        """Sensor periods covering ``duration`` (default: the scenario's)."""
        tm = self.config.timing
        return math.ceil(tm.steps(duration or self.duration) / tm.steps_per_period)

    def realise(
        self, seed: int | None = None, n_periods: int | None = None, duration: float | None = None
    ) -> Realisation:
        """Draw a network realisation covering ``duration`` (default: the scenario's), with
        the sensor's draws of the same seed when the sensor is not exact."""
        n = self.n_periods(duration) if n_periods is None else n_periods
        seed = self.seed if seed is None else seed
        real = self.network.realise(n, seed, self.config.timing.t)
        return real if self.sensor.exact else real.with_noise(sensor_noise(seed, n))

    def variant(self, **changes: Any) -> Scenario:
        """This scenario with some parameters changed: the one way to derive a variant.

        The keys (``p``, ``M``, ``H``, ``N``, the delay law, the losses, the mismatch, ...)
        are those of :data:`dualrate.scenarios.variant.VARIANT_KEYS`; a bad value raises
        ``ValueError("key: reason")`` naming the key.

        >>> from dualrate.scenarios import load_scenario
        >>> v = load_scenario("paper").variant(p=0.1, M=5, N=3)
        >>> v.network.lr.p, v.network.rl.max_consecutive, v.config.M, v.config.timing.N
        (0.1, 5, 5, 3)
        """
        from dualrate.scenarios.variant import derive

        return derive(self, changes)
