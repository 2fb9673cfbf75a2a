"""``dualrate fit-network``: fit the delay law and the per-link losses of a recorded trace.

Characterise a network from a trace (the format the runtime writes): shifted exponential
and shifted gamma delay laws with KS distances, the paper's median rule of thumb, per-link
loss rate, longest loss run and Gilbert-Elliott fits (netem gemodel names). An empty tau is
a round trip that did not complete; an empty loss cell is unknown.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

from dualrate.commands import _options as opt
from dualrate.errors import InputError
from dualrate.outputs import check_files

if TYPE_CHECKING:  # the fit is imported by run(), so that --help stays fast
    from dualrate.fit.network import NetworkFit
    from dualrate.fit.trace import Trace


def register(sub: Any) -> None:
    p = opt.add_command(sub, __name__, __doc__, run)
    p.add_argument("trace", metavar="TRACE.csv", help="trace file k,lr_lost,rl_lost,tau")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.add_argument("--plot", metavar="FILE.png", default=None, help="Figure 6-style histogram")
    p.add_argument(
        "--no-em", action="store_true", help="skip the Baum-Welch Gilbert-Elliott fit (faster)"
    )


def fit_trace(path: str, *, em: bool = True) -> tuple[Trace, NetworkFit]:
    """Read and fit a trace; fitting problems become :class:`InputError` on the file."""
    import numpy as np

    from dualrate.fit.network import fit_network
    from dualrate.fit.trace import Trace

    trace = Trace.read_csv(path)
    if not np.isfinite(trace.network_tau).any():
        raise InputError(path, "tau", "no completed round trip to fit")
    for col, arr in (("lr_lost", trace.lr_lost), ("rl_lost", trace.rl_lost)):
        if not np.isfinite(arr).any():
            raise InputError(path, col, "no known loss flag")
    return trace, fit_network(trace, em=em)


def run(args: argparse.Namespace) -> int:
    check_files((args.plot, "--plot"))
    trace, fit = fit_trace(args.trace, em=not args.no_em)
    if args.plot:
        plot_fit(trace, fit, args.plot)
    if args.json:
        print(json.dumps(fit.to_dict(), indent=2))
    else:
        print(format_fit(fit, args.trace))
    if args.plot:
        # stdout stays pure JSON with --json
        print(f"wrote {args.plot}", file=sys.stderr if args.json else sys.stdout)
    return 0


def plot_fit(trace: Trace, fit: NetworkFit, path: str) -> None:
    """The delay histogram with the fitted densities over it."""
    import numpy as np
    from matplotlib.patches import Rectangle

    from dualrate.plotting import plot_delay_histogram

    d = fit.delay
    lo, hi = d.minimum, d.maximum
    span = max(hi - lo, 1e-3)
    xs = np.linspace(max(0.0, lo - 0.05 * span), hi + 0.05 * span, 400)
    dens: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    e = d.exponential
    if e.phi > 0:
        dens[f"shifted exp. eta={e.eta * 1e3:.1f} ms, phi={e.phi * 1e3:.1f} ms"] = (xs, e.pdf(xs))
    if d.gamma is not None:
        g = d.gamma
        dens[f"shifted gamma k={g.shape:.2f}, theta={g.scale * 1e3:.1f} ms"] = (xs, g.pdf(xs))
    if d.rule_of_thumb is not None:
        rt = d.rule_of_thumb
        dens[f"rule of thumb eta=median={rt.eta * 1e3:.1f} ms"] = (xs, rt.pdf(xs))
    bins: Any = 40
    if d.resolution > 0:
        h = d.resolution
        n_bins = int(round((hi - lo) / h)) + 1
        if n_bins <= 200:
            bins = (lo - h / 2 + h * np.arange(n_bins + 1)) * 1e3  # the histogram is in ms
    fig = plot_delay_histogram(trace.delays, densities=dens, bins=bins)
    ax = fig.axes[0]
    heights = [p.get_height() for p in ax.patches if isinstance(p, Rectangle)]
    if heights:  # keep the histogram readable next to the rule of thumb's tall spike
        ax.set_ylim(0, 1.8 * max(heights))
    ax.set_title(f"round-trip delay: {d.n} round trips")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)


def format_fit(fit: NetworkFit, name: str = "") -> str:
    """A readable report of the fit."""
    d = fit.delay
    e = d.exponential
    ms = 1e3
    lines = [
        f"trace {name}: {fit.n_periods} periods, {d.n} completed round trips",
        "",
        "delay (ms)   min {:.3f}  median {:.3f}  mean {:.3f}  max {:.3f}{}".format(
            d.minimum * ms,
            d.median * ms,
            d.mean * ms,
            d.maximum * ms,
            f"  (rounded to {d.resolution * ms:g} ms)" if d.resolution else "",
        ),
        f"  shifted exponential (ML)   eta {e.eta * ms:8.3f}  phi {e.phi * ms:8.3f}"
        f"                 KS {e.ks:.4f}",
    ]
    if d.gamma is not None:
        g = d.gamma
        lines.append(
            f"  shifted gamma ({g.method:<10}) eta {g.eta * ms:8.3f}  shape {g.shape:6.3f}"
            f"  scale {g.scale * ms:7.3f}  KS {g.ks:.4f}"
        )
    if d.truncated is not None:
        tr = d.truncated
        lines.append(
            f"  truncated exponential (ML) eta {tr.eta * ms:8.3f}  phi {tr.phi * ms:8.3f}"
            f"  max {tr.max * ms:7.3f}    KS {tr.ks:.4f}"
        )
    if d.rule_of_thumb is not None:
        r = d.rule_of_thumb
        lines.append(
            f"  rule of thumb (median)     eta {r.eta * ms:8.3f}  phi {r.phi * ms:8.3f}"
            f"                 KS {r.ks:.4f}"
        )
    lines += [
        "",
        "losses       p        longest run  runs  mean run   GE p     r       1-h     1-k",
    ]
    for name_, link in (("lr", fit.lr), ("rl", fit.rl)):
        unknown = f" ({link.n_unknown} unknown)" if link.n_unknown else ""
        for fitted in (link.simple, link.em):
            if fitted is None:
                continue
            ge = fitted.model
            label = "simple" if fitted.method == "simple-gilbert" else "EM"
            head = (
                f"  {name_:<3} {link.p:8.4f}   {link.max_consecutive:6d}   {link.n_runs:7d}"
                f"  {link.mean_run:7.3f}"
                if fitted is link.simple
                else " " * 43
            )
            lines.append(
                f"{head}  {ge.p:.4f}  {ge.r:.4f}  {1 - ge.h:.4f}  {1 - ge.k:.4f}  {label}"
                + (unknown if fitted is link.simple else "")
            )
    lines.append(
        "  (Gilbert-Elliott, netem gemodel names: p = P(good->bad), r = P(bad->good), "
        "1-h = loss in bad, 1-k = loss in good)"
    )
    return "\n".join(lines)
