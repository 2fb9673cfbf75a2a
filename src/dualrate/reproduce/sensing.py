"""The sensing study: DI-P and DD-P with the state measured, and with the position only.

The paper's simulations measure the whole state; its experiment reads an encoder. This
study runs the section 5 scenario (``experiment``, with the dead zone) over Monte Carlo
realisations with three ways of sensing:

* ``state``: the exact state (the paper's simulations);
* ``kalman``: the encoder's position only, with the remote's Kalman filter;
* ``difference``: the position only, velocity by backward differences (the lab baseline);

the last two at the scenario's encoder resolution and at two added noise levels. E and O
are taken against the *ideal* nominal loop (exact state sensing, no noise), so that they
measure what the sensing costs; J1 and J2 are against DD-NP with the same sensor (4.4,
4.6). Every run is the batch engine's, which agrees with the reference simulator to 1e-9
(noise included, ``tests/test_batch_agreement.py``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dualrate.scenarios import Scenario
from dualrate.simulate import simulate
from dualrate.simulate.batch import realise_batch, simulate_batch
from dualrate.simulate.montecarlo import describe

NOISE_LEVELS = (0.0, 1e-4, 5e-4)
"""Added position noise, m (standard deviation): none (the encoder alone), 0.1 mm, 0.5 mm."""

ESTIMATORS = ("kalman", "difference")
STRATEGIES = ("dd-p", "di-p")


def _case(sc: Scenario, estimator: str | None, noise_std: float) -> Scenario:
    if estimator is None:
        return sc.variant(measures="state", quantum=0.0, noise_std=0.0)
    quantum = sc.sensor.quantum
    return sc.variant(
        measures="output", quantum=quantum, noise_std=noise_std, estimator=estimator
    )


def _indexes(y: np.ndarray, nom: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E (4.3) and O (4.5) of each run (rows of ``y``) against the response ``nom``."""
    E = np.abs(y - nom).sum(axis=1)
    O = np.maximum(np.abs(y.max(axis=1) - nom.max()), np.abs(y.min(axis=1) - nom.min()))
    return E, O


def _relative(v: np.ndarray, worst: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(worst > 0, 100.0 - 100.0 * v / worst, np.nan)


def sensing_study(sc: Scenario, seeds: int, duration: float | None = None) -> dict[str, Any]:
    """Run every case over ``seeds`` realisations (seeds ``sc.seed .. sc.seed + seeds - 1``).

    Returns a JSON-ready dict: ``{"seeds", "quantum", "cases": [{"sensing", "noise_std",
    strategy: {"E"|"O"|"J1"|"J2": describe(...)}}]}``.
    """
    dur = sc.duration if duration is None else duration
    ideal = simulate(_case(sc, None, 0.0).system(), "nominal", duration=dur).y
    n = sc.n_periods(dur)
    run_seeds = list(range(sc.seed, sc.seed + seeds))
    t = sc.config.timing.t
    cases: list[dict[str, Any]] = []
    plan: list[tuple[str | None, float]] = [(None, 0.0)]
    plan += [(e, s) for s in NOISE_LEVELS for e in ESTIMATORS]
    for estimator, noise_std in plan:
        v = _case(sc, estimator, noise_std)
        real = realise_batch(v.network, n, run_seeds, t, sensor=v.sensor)
        res = simulate_batch(
            v.system(), ["dd-np", *STRATEGIES], real, duration=dur, keep_y=True
        )
        E0, O0 = _indexes(res.y["dd-np"], ideal)
        row: dict[str, Any] = {"sensing": estimator or "state", "noise_std": noise_std}
        for name in STRATEGIES:
            E, O = _indexes(res.y[name], ideal)
            row[name] = {
                "E": describe(E),
                "O": describe(O),
                "J1": describe(_relative(E, E0)),
                "J2": describe(_relative(O, O0)),
            }
        cases.append(row)
    return {"seeds": seeds, "quantum": sc.sensor.quantum, "duration": dur, "cases": cases}


def velocity_figure(sc: Scenario, path: Path, noise_std: float = NOISE_LEVELS[1]) -> Any:
    """DI-P on the scenario's default seed: the true velocity at each ``k NT`` against the
    Kalman filter's and the backward difference's estimates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    true = None
    for estimator, style in (("difference", "C1."), ("kalman", "C2-")):
        v = _case(sc, estimator, noise_std)
        res = simulate(v.system(), "di-p", v.realise(), duration=v.duration)
        assert res.states is not None and res.estimates is not None
        k_t = np.arange(len(res.states)) * res.NT
        true = (k_t, res.states[:, 1])
        ax.plot(k_t, res.estimates[:, 1], style, ms=3, lw=1, label=f"{estimator} estimate")
    if true is not None:
        ax.plot(*true, "k-", lw=0.8, label="true velocity (Kalman run)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("velocity (m/s)")
    ax.set_title(
        f"DI-P, position-only sensing: quantum {sc.sensor.quantum:g} m, "
        f"noise {noise_std:g} m (seed {sc.seed})"
    )
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


def _cell(d: dict[str, Any], fmt: str = ".1f") -> str:
    if d["p50"] is None:
        return "-"
    return f"{d['p50']:{fmt}} [{d['p5']:{fmt}}, {d['p95']:{fmt}}]"


def markdown(study: dict[str, Any]) -> str:
    """The sensing table in Markdown, medians with their 5-95 % bands."""
    lines = [
        "## Sensing: the state against the position only",
        "",
        f"Scenario `experiment` over {study['seeds']} realisations; encoder quantum "
        f"{study['quantum']:g} m. E and O against the ideal nominal loop (exact state, no "
        "noise); J1 and J2 against DD-NP with the same sensor. Median [5 %, 95 %].",
        "",
        "| sensing | noise (m) | DD-P J1 | DD-P J2 | DD-P E | DI-P J1 | DI-P J2 | DI-P E |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in study["cases"]:
        cells = []
        for name in STRATEGIES:
            r = c[name]
            cells += [_cell(r["J1"]), _cell(r["J2"]), _cell(r["E"], ".3g")]
        lines.append(f"| {c['sensing']} | {c['noise_std']:g} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("![velocity](figure-velocity.png)")
    return "\n".join(lines) + "\n"


def text(study: dict[str, Any]) -> str:
    """The sensing table for the terminal: J1 and E medians with their bands."""
    lines = [
        f"Sensing ({study['seeds']} realisations, quantum {study['quantum']:g} m): "
        "J1 and E against the ideal nominal, median [p5, p95]",
        f"{'sensing':<11}{'noise m':>8}  {'DD-P J1':>20}  {'DD-P E':>20}  {'DI-P J1':>20}  "
        f"{'DI-P E':>24}",
    ]
    for c in study["cases"]:
        cells = []
        for name in STRATEGIES:
            cells += [_cell(c[name]["J1"]).rjust(20), _cell(c[name]["E"], ".3g").rjust(20)]
        lines.append(f"{c['sensing']:<11}{c['noise_std']:>8g}  " + "  ".join(cells))
    return "\n".join(lines)
