"""The paper's tables, computed: Table 1 with a Monte Carlo band, Tables 2 and 3, and two
studies beyond the paper (Table 1 with ``H = M + 1``; DD-P and DI-P over ``p x M``).

Seeds
-----
Everything is derived from the scenario's ``seed``: "ours" is that seed; the Monte Carlo
of Table 1 uses ``seed, seed + 1, ..., seed + N - 1``; grid point ``g`` of the ``p x M``
study uses its own independent seeds ``SeedSequence([seed, g]).generate_state(S)``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dualrate import paper_values
from dualrate.metrics import accumulated_error, overshoot_deviation, relative_index
from dualrate.network.realisation import Realisation
from dualrate.references import FilteredSteps
from dualrate.reproduce.montecarlo import (
    Summary,
    band,
    fast_system,
    pool_map,
    run_seeds,
    worker_reference,
    worker_scenario,
)
from dualrate.scenarios import Scenario
from dualrate.simulate import SimulationResult, simulate
from dualrate.summary import summarise

TABLE1_STRATEGIES = ("dd-np", "dd-p", "di-p")
GRID_P = (0.1, 0.2, 0.3, 0.4, 0.5)
GRID_M = (1, 2, 3, 4, 5)


def mc_seeds(sc: Scenario, n: int) -> list[int]:
    """Seeds of the Table 1 Monte Carlo: ``seed, seed + 1, ...``."""
    return [sc.seed + i for i in range(n)]


def grid_seeds(sc: Scenario, g: int, n: int) -> list[int]:
    """Independent seeds of grid point ``g``."""
    return [int(s) for s in np.random.SeedSequence([sc.seed, g]).generate_state(n)]


def indexes(summary: Summary, names: Sequence[str] = TABLE1_STRATEGIES) -> dict[str, Any]:
    """``{name: {E, J1, O, J2}}`` from a summary."""
    return {n: {k: summary[n][k] for k in ("E", "J1", "O", "J2")} for n in names}


def mc_bands(
    per_seed: Sequence[Summary], names: Sequence[str] = ("dd-p", "di-p")
) -> dict[str, Any]:
    """``{"seeds": N, name: {"J1": band, "J2": band}}`` over the per-seed summaries."""
    out: dict[str, Any] = {"seeds": len(per_seed)}
    for n in names:
        out[n] = {
            j: band([v for s in per_seed if (v := s[n][j]) is not None]) for j in ("J1", "J2")
        }
    return out


@dataclass(frozen=True)
class Table1:
    """Table 1: one realisation ("ours") and the Monte Carlo band."""

    ours: dict[str, Any]
    montecarlo: dict[str, Any]
    per_seed: list[Summary]

    def to_json(self) -> dict[str, Any]:
        return {"paper": paper_values.TABLE1, "ours": self.ours, "montecarlo": self.montecarlo}


def table1(
    sc: Scenario,
    results: Mapping[str, SimulationResult],
    n_seeds: int,
    *,
    H: int | None = None,
    dd_np_from: Sequence[Summary] | None = None,
    workers: int | None = None,
    progress: str | None = None,
) -> Table1:
    """Table 1 from the default-seed ``results`` and ``n_seeds`` more realisations.

    ``H`` overrides the packet horizon of the Monte Carlo runs (``results`` must have
    been run with the same one). ``dd_np_from``: per-seed summaries of an earlier Monte
    Carlo on the same seeds whose DD-NP to reuse instead of running it again; DD-NP has
    no prediction stage, so the packet horizon does not enter it.
    """
    ours = indexes(summarise(results, sc.reference))
    cfg = sc.variant(H=H).config if H is not None else None
    seeds = mc_seeds(sc, n_seeds)
    if dd_np_from is None:
        per_seed = run_seeds(
            sc, seeds, TABLE1_STRATEGIES, config=cfg, workers=workers, progress=progress
        )
    else:
        if len(dd_np_from) != n_seeds:
            raise ValueError("dd_np_from: one summary per seed is needed")
        per_seed = run_seeds(
            sc, seeds, ("dd-p", "di-p"), config=cfg, workers=workers, progress=progress
        )
        for summ, base in zip(per_seed, dd_np_from, strict=True):
            worst = base["dd-np"]
            summ["dd-np"] = dict(worst)
            for name in ("dd-p", "di-p"):
                for j, key in (("J1", "E"), ("J2", "O")):
                    v, w = summ[name][key], worst[key]
                    if v is None or w is None:
                        raise ValueError(f"{key}: missing in a per-seed summary")
                    summ[name][j] = relative_index(v, w)
    return Table1(ours, mc_bands(per_seed), per_seed)


def run_default(
    sc: Scenario,
    realisation: Realisation,
    *,
    H: int | None = None,
    reference: Callable[[float], float] | None = None,
) -> dict[str, SimulationResult]:
    """Nominal, DD-NP, DD-P and DI-P on one realisation."""
    cfg = sc.variant(H=H).config if H is not None else None
    system = fast_system(sc, config=cfg, reference=reference)
    return {
        n: simulate(system, n, realisation, duration=sc.duration)
        for n in ("nominal", *TABLE1_STRATEGIES)
    }


@dataclass(frozen=True)
class Mismatch:
    """Tables 2 and 3: DI-P with losses and delays, plant differing from the model.

    ``W[i_r][i_q]`` is the DI-P response for ``r = R[i_r]``, ``q = Q[i_q]``; the
    reference response ``Y_Nom`` is ``W[0][0]`` (q = r = 0), as in (4.7).
    """

    q: tuple[float, ...]
    r: tuple[float, ...]
    W: list[list[SimulationResult]]

    def _grid(self, f: Any) -> list[list[float]]:
        nom = self.W[0][0].y
        return [[f(w.y, nom) for w in row] for row in self.W]

    @property
    def E_W(self) -> list[list[float]]:
        """Accumulated error of each response against ``Y_Nom`` (4.7)."""
        return self._grid(accumulated_error)

    @property
    def O_W(self) -> list[list[float]]:
        """Overshoot deviation of each response against ``Y_Nom`` (4.9)."""
        return self._grid(overshoot_deviation)

    @staticmethod
    def _J(v: list[list[float]]) -> list[list[float]]:
        worst = v[-1][-1]
        return [[relative_index(x, worst) for x in row] for row in v]

    def _table(self, value: str, v: list[list[float]], index: str, paper: Any) -> dict[str, Any]:
        """``{q, r, value: v, index: J of v, paper}``: Table 2 or 3."""
        return {"q": list(self.q), "r": list(self.r), value: v, index: self._J(v), "paper": paper}

    def table2(self) -> dict[str, Any]:
        return self._table("E", self.E_W, "J3", paper_values.TABLE2)

    def table3(self) -> dict[str, Any]:
        return self._table("O", self.O_W, "J4", paper_values.TABLE3)


def mismatch(
    sc: Scenario,
    realisation: Realisation,
    q: Sequence[float] = paper_values.Q_VALUES,
    r: Sequence[float] = paper_values.R_VALUES,
    *,
    reference: Callable[[float], float] | None = None,
) -> Mismatch:
    """Run DI-P for every ``(r, q)`` on ``realisation``."""
    ref = reference if reference is not None else sc.reference
    W = [
        [
            simulate(
                fast_system(sc, q=qq, r=rr, reference=ref),
                "di-p",
                realisation,
                duration=sc.duration,
            )
            for qq in q
        ]
        for rr in r
    ]
    return Mismatch(tuple(q), tuple(r), W)


def _mismatch_seed(seed: int) -> tuple[list[list[float]], list[list[float]]]:
    sc = worker_scenario()
    m = mismatch(sc, sc.realise(seed), reference=worker_reference())
    return m.table2()["J3"], m.table3()["J4"]


def mismatch_band(
    sc: Scenario,
    n_seeds: int,
    *,
    workers: int | None = None,
    progress: str | None = None,
) -> dict[str, dict[str, list[list[float]]]]:
    """J3 and J4 of each cell over the realisations ``seed .. seed + n_seeds - 1``:
    ``{"J3": {"p5": [[...]], "p50": ..., "p95": ...}, "J4": ...}``."""
    per_seed = pool_map(
        sc, _mismatch_seed, mc_seeds(sc, n_seeds), workers=workers, progress=progress
    )
    out: dict[str, dict[str, list[list[float]]]] = {}
    for i, key in enumerate(("J3", "J4")):
        arr = np.asarray([v[i] for v in per_seed], dtype=float)
        out[key] = {f"p{p}": np.percentile(arr, p, axis=0).tolist() for p in (5, 50, 95)}
    return out


def grid(
    sc: Scenario,
    n_seeds: int,
    *,
    p_values: Sequence[float] = GRID_P,
    M_values: Sequence[int] = GRID_M,
    workers: int | None = None,
    progress: str | None = None,
) -> dict[str, Any]:
    """Median J1 (and J2) of DD-P and DI-P over ``p x M``; rows M, columns p.

    At each point both links lose packets with probability ``p``, capped at ``M`` in a
    row, and the controller is designed for that ``M`` (``H = M``). A point's seeds
    (:func:`grid_seeds`) run as one batch of the batch engine
    (:func:`~dualrate.simulate.batch.simulate_batch`), whose indexes agree with the
    reference simulator's to 1e-9 (``tests/test_batch_agreement.py``); the points are the
    tasks of the pool.
    """
    points = [sc.variant(p=p, M=M) for M in M_values for p in p_values]
    tasks = [(point, grid_seeds(sc, g, n_seeds)) for g, point in enumerate(points)]
    res = pool_map(sc, _grid_point, tasks, workers=workers, progress=progress, unit="point")
    shape = (len(M_values), len(p_values))
    out: dict[str, Any] = {"p": list(p_values), "M": list(M_values), "seeds_per_point": n_seeds}
    for name in ("dd-p", "di-p"):
        for jn in ("J1", "J2"):
            med = np.full(shape, np.nan)
            for g, point_res in enumerate(res):
                v = point_res[name][jn]
                v = v[~np.isnan(v)]
                if v.size:
                    med[np.unravel_index(g, shape)] = float(np.median(v))
            out.setdefault(name, {})[f"{jn}_p50"] = med.tolist()
    return out


def _grid_point(task: tuple[Scenario, list[int]]) -> dict[str, dict[str, np.ndarray]]:
    """One point of :func:`grid`: J1 and J2 of DD-P and DI-P on each of its seeds."""
    from dualrate.simulate.batch import realise_batch, simulate_batch

    point, seeds = task
    dur = point.duration
    real = realise_batch(
        point.network, point.n_periods(dur), seeds, point.config.timing.t, sensor=point.sensor
    )
    res = simulate_batch(point.system(), ["dd-p", "di-p"], real, duration=dur)
    return {n: {"J1": res.J1[n], "J2": res.J2[n]} for n in ("dd-p", "di-p")}


def _mismatch_filter(filter_tau: float) -> tuple[list[list[float]], list[list[float]]]:
    sc = worker_scenario()
    ref = sc.reference
    if not isinstance(ref, FilteredSteps):
        raise ValueError("reference: the filter study needs filtered steps")
    other = replace(sc, reference=replace(ref, filter_tau=filter_tau))
    m = mismatch(other, sc.realise())
    return m.table2()["J3"], m.table3()["J4"]


def filter_sensitivity(
    sc: Scenario,
    filter_taus: Sequence[float] = (0.25, 0.5, 1.0),
    *,
    workers: int | None = None,
) -> dict[str, Any] | None:
    """J3 and J4 on the default realisation for other time constants of the reference's
    prefilter (the paper gives none); ``None`` unless the reference is filtered steps.

    ``{"filter_tau": [...], "J3": [grid per filter_tau], "J4": [...]}``.
    """
    if not isinstance(sc.reference, FilteredSteps):
        return None
    res = pool_map(sc, _mismatch_filter, list(filter_taus), workers=workers)
    return {
        "filter_tau": list(filter_taus),
        "scenario_filter_tau": sc.reference.filter_tau,
        "J3": [r[0] for r in res],
        "J4": [r[1] for r in res],
    }


def delay_only(sc: Scenario, n_seeds: int = 5, *, workers: int | None = None) -> dict[str, Any]:
    """DD-NP and DD-P with no loss (p = 0) on the first ``n_seeds`` Table 1 seeds.

    Without losses the prediction stage never acts, so DD-P equals DD-NP; what is left
    is the error of the delay-dependent retuning alone.
    """
    net = sc.variant(p=0.0).network
    per_seed = run_seeds(sc, mc_seeds(sc, n_seeds), ("dd-np", "dd-p"), network=net, workers=workers)
    return {
        "seeds": n_seeds,
        "E_dd-np": [s["dd-np"]["E"] for s in per_seed],
        "E_dd-p": [s["dd-p"]["E"] for s in per_seed],
    }
