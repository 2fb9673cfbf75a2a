"""Network realisations of many runs at once: :class:`BatchRealisation`, :func:`realise_batch`.

Examples
--------
>>> from dualrate.scenarios import load_scenario
>>> sc = load_scenario("paper")
>>> real = realise_batch(sc.network, 10, seeds=[1, 2, 3], t=sc.config.timing.t)
>>> len(real), real.n_periods
(3, 10)
>>> one = sc.network.realise(10, 2, sc.config.timing.t)
>>> bool((real.run(1).rl_lost == one.rl_lost).all())
True
>>> from dualrate.sensing import Sensor
>>> noisy = realise_batch(sc.network, 10, seeds=[1, 2], t=sc.config.timing.t,
...                       sensor=Sensor("output", noise_std=1e-4))
>>> noisy.noise.shape, real.noise is None
((2, 10), True)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from dualrate.network.loss.base import LossModel
from dualrate.network.loss.bernoulli import Bernoulli
from dualrate.network.model import NetworkModel
from dualrate.network.realisation import Realisation
from dualrate.plant import FloatArray
from dualrate.sensing import Sensor, sensor_noise_batch
from dualrate.simulate.batch.pcg import pcg64_uniforms
from dualrate.simulate.batch.seeding import spawn_states, spawned_rngs

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class BatchRealisation:
    """Losses and delays of ``R`` runs of ``K`` sensor periods each; mirrors
    :class:`dualrate.network.realisation.Realisation` row by row.

    Attributes
    ----------
    lr_lost, rl_lost : ndarray of bool, shape (R, K)
        Measurement and control packet lost.
    tau : ndarray of float, shape (R, K)
        Round-trip delay, s, rounded to the basic period; NaN where the packet is lost.
    noise : ndarray of float, shape (R, K), or None
        The sensor's standard-normal draws (:func:`dualrate.sensing.sensor_noise_batch`);
        ``None`` reads as zeros, as :meth:`Realisation.z
        <dualrate.network.realisation.Realisation.z>` does.
    """

    lr_lost: BoolArray
    rl_lost: BoolArray
    tau: FloatArray
    noise: FloatArray | None = None

    def __post_init__(self) -> None:
        if not (self.lr_lost.shape == self.rl_lost.shape == self.tau.shape):
            raise ValueError("realisation: arrays differ in shape")
        if self.tau.ndim != 2:
            raise ValueError("realisation: arrays must be (runs, periods)")
        if self.noise is not None and self.noise.shape != self.tau.shape:
            raise ValueError("realisation: noise must be (runs, periods) as the losses")

    def __len__(self) -> int:
        return int(self.tau.shape[0])

    @property
    def n_periods(self) -> int:
        """Sensor periods per run."""
        return int(self.tau.shape[1])

    def run(self, i: int) -> Realisation:
        """Run ``i`` as a :class:`Realisation` (for the reference simulator), with its
        sensor draws when there are any."""
        noise = None if self.noise is None else self.noise[i].copy()
        return Realisation(
            self.lr_lost[i].copy(), self.rl_lost[i].copy(), self.tau[i].copy(), noise
        )

    def z(self, k: int) -> FloatArray | None:
        """The sensor's draws of period k, one per run (``None`` without draws: zeros)."""
        return None if self.noise is None else self.noise[:, k]

    def select(self, sl: slice) -> BatchRealisation:
        """The runs of ``sl``."""
        noise = None if self.noise is None else self.noise[sl]
        return BatchRealisation(self.lr_lost[sl], self.rl_lost[sl], self.tau[sl], noise)

    @classmethod
    def stack(cls, runs: Sequence[Realisation], n_periods: int | None = None) -> BatchRealisation:
        """Stack single realisations (truncated to ``n_periods``, default the shortest).

        The sensor draws are stacked when any run has them (zeros for a run without, which
        reads them as zeros); ``noise`` is ``None`` when none has.
        """
        if not runs:
            raise ValueError("runs: at least one realisation is needed")
        n = min(len(r) for r in runs) if n_periods is None else n_periods
        if any(len(r) < n for r in runs):
            raise ValueError(f"runs: every realisation needs {n} periods")
        noise = None
        if any(r.noise is not None for r in runs):
            noise = np.stack(
                [np.zeros(n) if r.noise is None else np.asarray(r.noise[:n]) for r in runs]
            ).astype(float)
        return cls(
            np.stack([r.lr_lost[:n] for r in runs]).astype(bool),
            np.stack([r.rl_lost[:n] for r in runs]).astype(bool),
            np.stack([np.asarray(r.tau[:n], dtype=float) for r in runs]),
            noise,
        )


def cap_runs_batch(lost: BoolArray, cap: int | None) -> BoolArray:
    """Mirrors :func:`dualrate.network.loss.base.cap_runs` on every row of ``lost`` at once.

    ``cap_runs`` walks one row in a Python loop; this copy walks the periods (columns) once
    for all rows, with the same rule: a loss after ``cap`` consecutive ones is delivered.
    """
    if cap is None:
        return lost
    out = lost.copy()
    run = np.zeros(lost.shape[0], dtype=np.int64)
    for i in range(lost.shape[1]):
        col = out[:, i] & (run < cap)
        out[:, i] = col
        run = np.where(col, run + 1, 0)
    return out


def realise_batch(
    network: NetworkModel,
    n_periods: int,
    seeds: Sequence[int],
    t: float,
    *,
    sensor: Sensor | None = None,
) -> BatchRealisation:
    """One realisation per seed, identical to ``network.realise(n_periods, seed, t)``.

    Mirrors :meth:`dualrate.network.model.NetworkModel.realise`, and with ``sensor``
    :meth:`Scenario.realise <dualrate.scenarios.Scenario.realise>`: when ``sensor`` is
    given and not exact, ``noise`` holds :func:`~dualrate.sensing.sensor_noise_batch` of
    the same seeds. Run ``i`` is therefore what ``dualrate simulate --seed seeds[i]`` sees.
    The Bernoulli loss models (the draws of :meth:`~dualrate.network.loss.Bernoulli.sample`)
    and a delay law that draws from uniforms are drawn for all seeds at once (``_stream``), and
    the losses capped for all runs at once (:func:`cap_runs_batch`); other loss models and
    laws are drawn by their own ``sample``.
    """
    raw, tau = _draw(network, n_periods, seeds)
    lost = {}
    for name, model in (("lr", network.lr), ("rl", network.rl)):
        cap = model.max_consecutive if isinstance(model, Bernoulli) else None
        lost[name] = cap_runs_batch(raw[name], cap)
    tau = np.round(tau / t) * t
    tau = np.where(lost["rl"], np.nan, tau)
    noise = None
    if sensor is not None and not sensor.exact:
        noise = sensor_noise_batch(seeds, n_periods)
    return BatchRealisation(lost["lr"], lost["rl"], tau, noise)


def _draw(
    network: NetworkModel, n_periods: int, seeds: Sequence[int]
) -> tuple[dict[str, BoolArray], FloatArray]:
    """The raw losses of both links (before their caps) and the delays, ``(R, K)`` each, from
    the three children ``SeedSequence(seed).spawn(3)`` of every seed (``lr``, ``rl``, the
    delay): :func:`_stream` of each. The numbers are the same as drawing them seed by seed."""
    lr, rl, delay = network.lr, network.rl, network.delay

    def losses(m: LossModel) -> Callable[[FloatArray], BoolArray] | None:
        return (lambda u: u < m.p) if isinstance(m, Bernoulli) else None

    delays = delay.from_uniform if delay.draws_uniform else None
    raw = {
        "lr": _stream(seeds, 0, n_periods, losses(lr), lr.sample, bool),
        "rl": _stream(seeds, 1, n_periods, losses(rl), rl.sample, bool),
    }
    return raw, _stream(seeds, 2, n_periods, delays, delay.sample, float)


def _stream(
    seeds: Sequence[int],
    j: int,
    n: int,
    of_uniform: Callable[[FloatArray], npt.NDArray[Any]] | None,
    sample: Callable[[np.random.Generator, int], npt.NDArray[Any]],
    dtype: type,
) -> npt.NDArray[Any]:
    """Stream ``j`` of every seed, ``(R, n)``. A stream that is a function of
    ``rng.random(n)`` (``of_uniform``: a Bernoulli loss, a law that
    :attr:`~dualrate.network.delay.base.DelayLaw.draws_uniform`) is drawn for all seeds at
    once (:func:`~dualrate.simulate.batch.pcg.pcg64_uniforms`) when every seed is one entropy
    word; otherwise each seed's numpy generator draws it, ``sample`` for any other model."""
    if of_uniform is not None:
        try:
            words = spawn_states(seeds, j)
        except ValueError:  # a seed beyond one entropy word: numpy's generators
            pass
        else:
            return of_uniform(pcg64_uniforms(words, n))
    rngs = spawned_rngs(seeds, j)
    if of_uniform is not None:
        rows = [of_uniform(rng.random(n)) for rng in rngs]
    else:
        rows = [sample(rng, n) for rng in rngs]
    return np.array(rows, dtype=dtype).reshape(len(seeds), n)
