"""Figures: responses with loss markers (Figures 7, 8, 10, 11 style) and delay histograms.

Functions return the matplotlib figure; they never call ``plt.show()``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from dualrate.network.realisation import Realisation  # noqa: E402
from dualrate.simulate.result import SimulationResult  # noqa: E402

COLORS = {"nominal": "k", "dd-np": "tab:red", "dd-p": "tab:orange", "di-p": "tab:green"}
STYLES = {"nominal": "--", "dd-np": "-", "dd-p": "-", "di-p": "-"}


def consecutive_counts(lost: Sequence[bool] | np.ndarray) -> np.ndarray:
    """For each period, how many losses in a row end there (0 where delivered).

    >>> consecutive_counts([True, True, False, True]).tolist()
    [1, 2, 0, 1]
    """
    out = np.zeros(len(lost), dtype=int)
    run = 0
    for i, v in enumerate(lost):
        run = run + 1 if v else 0
        out[i] = run
    return out


def loss_markers(ax: Any, realisation: Realisation, NT: float, scale: float, base: float) -> None:
    """Dots at each lost packet, their height the number of consecutive losses.

    Control-packet (rl) losses stack upwards from ``base``, measurement (lr) losses
    downwards, ``scale`` per loss.
    """
    for lost, color, label, sign in (
        (realisation.rl_lost, "tab:blue", "control packet lost (rl)", 1.0),
        (realisation.lr_lost, "tab:purple", "measurement lost (lr)", -1.0),
    ):
        c = consecutive_counts(lost)
        k = np.nonzero(c)[0]
        if len(k):
            ax.plot(k * NT, base + sign * c[k] * scale, ".", color=color, ms=4, label=label)


def plot_responses(
    results: Mapping[str, SimulationResult],
    realisation: Realisation | None = None,
    *,
    title: str = "",
    path: str | Path | None = None,
) -> Figure:
    """Outputs of several strategies over time, with loss markers under them."""
    fig, (ax, axu) = plt.subplots(
        2, 1, figsize=(10, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.2]}
    )
    first = next(iter(results.values()))
    ax.plot(first.t, first.r, color="0.6", lw=1, label="reference")
    for name, res in results.items():
        ax.plot(res.t, res.y, STYLES.get(name, "-"), color=COLORS.get(name), lw=1.2, label=name)
        axu.plot(res.t, res.u, STYLES.get(name, "-"), color=COLORS.get(name), lw=0.8, label=name)
    if realisation is not None:
        lo, hi = float(np.min(first.r)), float(np.max(first.r))
        span = (hi - lo) or 1.0
        loss_markers(ax, realisation, first.NT, scale=0.04 * span, base=lo - 0.25 * span)
    ax.set_ylabel("y (m)")
    axu.set_ylabel("u (c.a.u.)")
    axu.set_xlabel("t (s)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    axu.grid(alpha=0.3)
    return _finish(fig, ax, path)


def plot_delay_histogram(
    tau: Sequence[float] | np.ndarray,
    *,
    path: str | Path | None = None,
    bins: int = 40,
    densities: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Figure:
    """Figure 6: histogram of the round-trip delays (s), optionally with fitted densities."""
    x = np.asarray(tau, dtype=float)
    x = x[np.isfinite(x)]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(x * 1e3, bins=bins, density=True, color="tab:blue", alpha=0.7, label="measured")
    for name, (xs, ps) in (densities or {}).items():
        ax.plot(np.asarray(xs) * 1e3, np.asarray(ps) / 1e3, lw=1.5, label=name)
    ax.set_xlabel("round-trip delay tau (ms)")
    ax.set_ylabel("density (1/ms)")
    ax.legend(fontsize=8)
    return _finish(fig, ax, path)


def close(fig: Figure) -> None:
    """Release a figure's memory (a command that only writes a figure's file calls it)."""
    plt.close(fig)


def _finish(fig: Figure, ax: Any, path: str | Path | None) -> Figure:
    """Grid on the main axes, tight layout, saved to ``path`` when given."""
    ax.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
