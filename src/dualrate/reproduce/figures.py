"""Figures 6-9 and 12 of the paper as PNG files; each function returns the figure."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from dualrate.network.delay import ShiftedExponential  # noqa: E402
from dualrate.network.delay.base import DelayLaw  # noqa: E402
from dualrate.network.realisation import Realisation  # noqa: E402
from dualrate.plotting import COLORS, STYLES, close, loss_markers, plot_delay_histogram  # noqa: E402, F401
from dualrate.plotting import plot_responses as _plot_responses  # noqa: E402
from dualrate.reproduce.lissajous import Lissajous  # noqa: E402
from dualrate.simulate import SimulationResult  # noqa: E402


def figure6(realisation: Realisation, law: DelayLaw, path: str | Path) -> Figure:
    """Delay histogram of the realisation, with the law's density when it is known."""
    dens = None
    if isinstance(law, ShiftedExponential):
        xs = np.linspace(law.lower, law.upper, 200)
        top = 1.0 - np.exp(-(law.max - law.eta) / law.phi)
        ps = np.exp(-(xs - law.eta) / law.phi) / law.phi / top
        dens = {f"law: eta={law.eta:g} s, phi={law.phi:g} s, max={law.max:g} s": (xs, ps)}
    fig = plot_delay_histogram(realisation.tau, densities=dens, bins=20)
    n = int(np.isfinite(realisation.tau).sum())
    fig.axes[0].set_title(
        f"Figure 6: round-trip delays of the realisation ({n} delivered control packets)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig


def responses(
    results: Mapping[str, SimulationResult],
    realisation: Realisation | None,
    title: str,
    path: str | Path,
) -> Figure:
    """Outputs with loss markers whose height is the count of consecutive losses."""
    return _plot_responses(results, realisation, title=title, path=path)


def figure12(
    lis: Lissajous,
    path: str | Path,
    *,
    realisation_y: Realisation | None = None,
    title: str | None = None,
) -> Figure:
    """The X-Y path of each strategy (steady cycle) and both axes over time with losses.

    ``realisation_y``: the Y axis's own losses, when the axes do not share one network (the
    UDP run of ``experiment``); ``title``: the title over the axes' plots instead of the
    shared-network one."""
    fig = plt.figure(figsize=(12, 6.5))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.1, 1.4])
    ax = fig.add_subplot(gs[:, 0])
    axx = fig.add_subplot(gs[0, 1])
    axy = fig.add_subplot(gs[1, 1], sharex=axx)
    nom = lis.x["nominal"]
    dt = float(nom.t[1] - nom.t[0])
    start = 0
    if lis.period is not None and lis.period < nom.t[-1]:
        start = len(nom.t) - int(round(lis.period / dt)) - 1
    ax.plot(nom.r[start:], lis.y["nominal"].r[start:], color="0.6", lw=1, label="reference")
    for name in lis.x:
        ax.plot(
            lis.x[name].y[start:],
            lis.y[name].y[start:],
            STYLES.get(name, "-"),
            color=COLORS.get(name),
            lw=1.2,
            label=name,
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    t0 = float(nom.t[start])
    ax.set_title(f"Figure 12: path for t >= {t0:.0f} s" + (" (one cycle)" if start else ""))
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    reals = (lis.realisation, lis.realisation if realisation_y is None else realisation_y)
    for axis, res, real in ((axx, lis.x, reals[0]), (axy, lis.y, reals[1])):
        first = next(iter(res.values()))
        axis.plot(first.t, first.r, color="0.6", lw=1)
        for name, r in res.items():
            axis.plot(r.t, r.y, STYLES.get(name, "-"), color=COLORS.get(name), lw=1, label=name)
        lo, hi = float(np.min(first.r)), float(np.max(first.r))
        span = (hi - lo) or 1.0
        loss_markers(axis, real, first.NT, scale=0.04 * span, base=lo - 0.25 * span)
        axis.grid(alpha=0.3)
    axx.set_ylabel("x (m)")
    axy.set_ylabel("y (m)")
    axy.set_xlabel("t (s)")
    axx.set_title(title or "both axes share one packet per period: same losses (dots) and delays")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig
