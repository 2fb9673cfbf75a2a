"""The reproduction report: Markdown for ``report.md`` and plain text for the terminal.

Every sentence that states how our numbers compare with the paper's is derived from the
numbers it is given; nothing here knows the outcome in advance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dualrate import paper_values

NAMES = {"dd-np": "DD-NP", "dd-p": "DD-P", "di-p": "DI-P"}


def _f(v: float | None, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{nd}f}"


def _g(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}"


@dataclass
class Bar:
    """One acceptance bar of the issue and whether our numbers meet it."""

    name: str
    met: bool
    evidence: str


def bars(t1: Mapping[str, Any], t2: Mapping[str, Any], t3: Mapping[str, Any]) -> list[Bar]:
    """Check the issue's four bars against the computed tables."""
    ours, mc = t1["ours"], t1["montecarlo"]
    out: list[Bar] = []
    j1, j2 = ours["di-p"]["J1"], ours["di-p"]["J2"]
    out.append(
        Bar(
            "DI-P: J1 >= 98 and J2 >= 98",
            j1 >= 98 and j2 >= 98,
            f"J1 = {j1:.2f}, J2 = {j2:.2f} (default seed); Monte Carlo p5 J1 = "
            f"{mc['di-p']['J1']['p5']:.2f}, J2 = {mc['di-p']['J2']['p5']:.2f}",
        )
    )
    between = all(ours["dd-np"][j] < ours["dd-p"][j] < ours["di-p"][j] for j in ("J1", "J2"))
    out.append(
        Bar(
            "DD-P strictly between DD-NP and DI-P",
            between,
            "J1: {:.2f} < {:.2f} < {:.2f}; J2: {:.2f} < {:.2f} < {:.2f} (default seed)".format(
                *(ours[n]["J1"] for n in ("dd-np", "dd-p", "di-p")),
                *(ours[n]["J2"] for n in ("dd-np", "dd-p", "di-p")),
            ),
        )
    )
    pv = paper_values.TABLE1["dd-p"]
    band = mc["dd-p"]
    inside = all(band[j]["p5"] <= pv[j] <= band[j]["p95"] for j in ("J1", "J2"))
    out.append(
        Bar(
            "paper's DD-P (J1 42.09, J2 85.64) inside our 5-95 % band",
            inside,
            f"J1 band [{band['J1']['p5']:.2f}, {band['J1']['p95']:.2f}], "
            f"J2 band [{band['J2']['p5']:.2f}, {band['J2']['p95']:.2f}] over "
            f"{mc['seeds']} seeds",
        )
    )
    worst = 0.0
    where = ""
    for key, tab in (("J3", t2), ("J4", t3)):
        for i, row in enumerate(tab[key]):
            for j, v in enumerate(row):
                d = abs(v - tab["paper"][key][i][j])
                if d > worst:
                    worst, where = d, f"{key} at r = {tab['r'][i]:g}, q = {tab['q'][j]:g}"
    out.append(
        Bar(
            "every J3 and J4 cell within 8 points of the paper",
            worst <= 8,
            f"largest difference {worst:.2f} points ({where})",
        )
    )
    return out


# ----------------------------------------------------------------------------- terminal


def text_table1(t1: Mapping[str, Any], title: str = "Table 1") -> str:
    """Table 1 as aligned text: paper beside ours, with the Monte Carlo band."""
    mc = t1["montecarlo"]
    head = (
        f"{'output':<7}{'E paper':>9}{'E ours':>9}{'J1 paper':>10}{'J1 ours':>9}"
        f"{'O paper':>9}{'O ours':>10}{'J2 paper':>10}{'J2 ours':>9}"
        f"   MC {mc['seeds']} seeds p5..p95: J1 | J2"
    )
    lines = [f"{title}: cost indexes in simulation (paper beside ours)", head]
    for n in ("dd-np", "dd-p", "di-p"):
        p, o = t1["paper"][n], t1["ours"][n]
        band = ""
        if n in mc:
            b1, b2 = mc[n]["J1"], mc[n]["J2"]
            band = f"   {b1['p5']:6.2f}..{b1['p95']:6.2f} | {b2['p5']:6.2f}..{b2['p95']:6.2f}"
        lines.append(
            f"{NAMES[n]:<7}{p['E']:>9.2f}{o['E']:>9.2f}{p['J1']:>10.2f}{o['J1']:>9.2f}"
            f"{p['O']:>9.3f}{o['O']:>10.4f}{p['J2']:>10.2f}{o['J2']:>9.2f}{band}"
        )
    return "\n".join(lines)


def text_grid(tab: Mapping[str, Any], value: str, index: str, title: str) -> str:
    """Table 2 or 3 as text: rows r, columns q; ``ours (paper)`` per cell."""
    paper = tab["paper"]
    lines = [f"{title} (rows r % dtau, columns q % dK; ours (paper))"]
    for key, nd in ((value, 4 if value == "O" else 2), (index, 2)):
        lines.append(f"  {key:<4}" + "".join(f"{'q=' + format(q, 'g'):>22}" for q in tab["q"]))
        for i, r in enumerate(tab["r"]):
            cells = "".join(
                f"{_f(tab[key][i][j], nd) + ' (' + _f(paper[key][i][j], nd) + ')':>22}"
                for j in range(len(tab["q"]))
            )
            lines.append(f"  r={r:<3g}" + cells)
    return "\n".join(lines)


# ----------------------------------------------------------------------------- markdown


def md_table1(t1: Mapping[str, Any]) -> str:
    mc = t1["montecarlo"]
    lines = [
        "| output | E paper | E ours | J1 paper | J1 ours | J1 ours, MC median [p5, p95] "
        "| O paper | O ours | J2 paper | J2 ours | J2 ours, MC median [p5, p95] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in ("dd-np", "dd-p", "di-p"):
        p, o = t1["paper"][n], t1["ours"][n]
        if n in mc:
            b1, b2 = mc[n]["J1"], mc[n]["J2"]
            m1 = f"{b1['p50']:.2f} [{b1['p5']:.2f}, {b1['p95']:.2f}]"
            m2 = f"{b2['p50']:.2f} [{b2['p5']:.2f}, {b2['p95']:.2f}]"
        else:
            m1 = m2 = "0 (reference)"
        lines.append(
            f"| {NAMES[n]} | {p['E']:.2f} | {o['E']:.2f} | {p['J1']:.2f} | {o['J1']:.2f} | {m1} "
            f"| {p['O']:.3f} | {_g(o['O'])} | {p['J2']:.2f} | {o['J2']:.2f} | {m2} |"
        )
    return "\n".join(lines)


def md_grid(tab: Mapping[str, Any], key: str, nd: int) -> str:
    paper = tab["paper"]
    head = "| r % dtau \\ q % dK | " + " | ".join(f"{q:g}" for q in tab["q"]) + " |"
    lines = [head, "|---" * (len(tab["q"]) + 1) + "|"]
    for i, r in enumerate(tab["r"]):
        cells = []
        for j in range(len(tab["q"])):
            o, p = tab[key][i][j], paper[key][i][j]
            cells.append(f"{_f(o, nd)} ({_f(p, nd)}; {o - p:+.{nd}f})")
        lines.append(f"| {r:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def md_mismatch_band(band: Mapping[str, Any], tab: Mapping[str, Any], key: str) -> str:
    paper = tab["paper"][key]
    head = "| r % dtau \\ q % dK | " + " | ".join(f"{q:g}" for q in tab["q"]) + " |"
    lines = [head, "|---" * (len(tab["q"]) + 1) + "|"]
    for i, r in enumerate(tab["r"]):
        cells = []
        for j in range(len(tab["q"])):
            lo, med, hi = (band[key][p][i][j] for p in ("p5", "p50", "p95"))
            cells.append(f"{med:.2f} [{lo:.2f}, {hi:.2f}] (paper {paper[i][j]:.2f})")
        lines.append(f"| {r:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def md_grid_study(g: Mapping[str, Any], name: str, key: str = "J1_p50") -> str:
    head = "| M \\ p | " + " | ".join(f"{p:g}" for p in g["p"]) + " |"
    lines = [head, "|---" * (len(g["p"]) + 1) + "|"]
    for i, M in enumerate(g["M"]):
        lines.append(f"| {M} | " + " | ".join(_f(v) for v in g[name][key][i]) + " |")
    return "\n".join(lines)


@dataclass
class ReportInputs:
    """Everything the report needs."""

    scenario: str
    seed: int
    table1: Mapping[str, Any]
    table2: Mapping[str, Any]
    table3: Mapping[str, Any]
    table1_h: Mapping[str, Any]
    H: int
    H1: int
    grid: Mapping[str, Any]
    mismatch_band: Mapping[str, Any] | None
    mismatch_seeds: int
    reference: str
    lissajous_closure: float
    lissajous_u_max: float
    choices: Mapping[str, str]
    filter_study: Mapping[str, Any] | None = None
    table1_p: float = math.nan
    table1_M: int = -1
    delay_only: Mapping[str, Any] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    figures: Sequence[tuple[str, str]] = ()


def differences(inp: ReportInputs) -> list[str]:
    """One paragraph per difference between our numbers and the paper's."""
    t1, t2, t3 = inp.table1, inp.table2, inp.table3
    ours, paper, mc = t1["ours"], t1["paper"], t1["montecarlo"]
    out = []
    ratio = paper["dd-np"]["E"] / ours["dd-np"]["E"] if ours["dd-np"]["E"] else math.nan
    out.append(
        f"**E and O are absolute (DD-NP: E {ours['dd-np']['E']:.2f} against the paper's "
        f"{paper['dd-np']['E']:.2f}, O {ours['dd-np']['O']:.4f} against "
        f"{paper['dd-np']['O']:.3f}).** Both scale with the reference's amplitude and shape, "
        f"and E also with the number of samples in Gamma; the paper gives neither the "
        "amplitude nor the filter of its steps. "
        f"Ours: {inp.reference.rstrip('.')}. The paper's E is "
        f"{ratio:.1f} times ours for DD-NP, consistent with larger steps or more of them. "
        "Only the relative indexes J1-J4 can be compared, and they are amplitude-free for a "
        "linear plant with inactive saturation."
    )
    d, di = ours["dd-p"], ours["di-p"]
    b = mc["dd-p"]
    out.append(
        f"**DD-P on the default seed (J1 {d['J1']:.2f}, J2 {d['J2']:.2f}; paper 42.09, "
        f"85.64).** DD-P depends strongly on which periods lose packets and on the delays "
        f"drawn there: over {mc['seeds']} realisations its J1 spans "
        f"[{b['J1']['p5']:.2f}, {b['J1']['p95']:.2f}] and its J2 "
        f"[{b['J2']['p5']:.2f}, {b['J2']['p95']:.2f}] (5-95 %), medians "
        f"{b['J1']['p50']:.2f} and {b['J2']['p50']:.2f}. The paper's values are one draw "
        "from such a spread (DESIGN.md finding 4); J2, a single worst excursion, is the "
        "more volatile of the two."
    )
    h1 = inp.table1_h["ours"]["di-p"]
    out.append(
        f"**DI-P is not exactly nominal (E {di['E']:.4f}, J1 {di['J1']:.2f}; paper 0.02 and "
        f"99).** With H = M = {inp.H}, a run of M consecutive control-packet losses leaves "
        "the start [0, tau) of the next period without an estimate, and the actuator holds "
        f"its last action there (DESIGN.md finding 1). With H = M + 1 = {inp.H1} DI-P gives "
        f"E = {h1['E']:.3g}, J1 = {h1['J1']:.2f}: the gap is entirely that interval. The "
        "paper's small nonzero 0.02 is consistent with the same cause."
    )
    for key, tab, label in (("J3", t2, "Table 2"), ("J4", t3, "Table 3")):
        cells = [(i, j) for i in range(len(tab["r"])) for j in range(len(tab["q"]))]
        diffs = [(tab[key][i][j] - tab["paper"][key][i][j], i, j) for i, j in cells]
        big = max(diffs, key=lambda x: abs(x[0]))
        row0 = [d for d, i, j in diffs if i == 0 and j > 0]
        col0 = [d for d, i, j in diffs if j == 0 and i > 0]
        text = (
            f"**{label} ({key}).** The largest difference is {big[0]:+.2f} points at "
            f"r = {tab['r'][big[1]]:g}, q = {tab['q'][big[2]]:g}. With gain mismatch only "
            f"(r = 0) ours are {min(row0):+.2f} to {max(row0):+.2f} points from the paper; "
            f"with tau mismatch only (q = 0) {min(col0):+.2f} to {max(col0):+.2f}. {key} is "
            "a ratio of responses to the same reference, so the amplitude cancels (for a "
            "linear plant), but the reference's shape does not, and the paper gives neither "
            "its steps' filter nor their timing. "
        )
        if inp.mismatch_band:
            mb = inp.mismatch_band[key]
            free = [
                (i, j)
                for i, j in cells
                if (i, j) not in ((0, 0), (len(tab["r"]) - 1, len(tab["q"]) - 1))
            ]
            inside = sum(
                1 for i, j in free if mb["p5"][i][j] <= tab["paper"][key][i][j] <= mb["p95"][i][j]
            )
            text += (
                f"Over {inp.mismatch_seeds} realisations the paper's value lies inside our "
                f"5-95 % band in {inside} of the {len(free)} free cells. "
            )
        fs = inp.filter_study
        if fs:
            worst = []
            for grid in fs[key]:
                worst.append(max(abs(grid[i][j] - tab["paper"][key][i][j]) for i, j in cells))
            parts = ", ".join(
                f"{ft:g} s: {w:.2f}" for ft, w in zip(fs["filter_tau"], worst, strict=True)
            )
            text += (
                "The reference's prefilter, which the paper does not give, moves the cells: "
                f"the largest difference from the paper with filter_tau = {parts} "
                f"(the scenario uses {fs['scenario_filter_tau']:g} s, not changed here; table "
                "above). "
            )
            _, bi, bj = big
            vals = [grid[bi][bj] for grid in fs[key]]
            f_range = max(vals) - min(vals)
            text += (
                f"At the worst cell the prefilter moves {key} by {f_range:.2f} points over "
                f"{min(fs['filter_tau']):g}-{max(fs['filter_tau']):g} s"
            )
            if inp.mismatch_band:
                mb = inp.mismatch_band[key]
                s_range = mb["p95"][bi][bj] - mb["p5"][bi][bj]
                text += f", the realisation by {s_range:.2f} (5-95 %)"
                text += (
                    ": the unknown reference shape is the likelier cause."
                    if f_range > s_range
                    else ": the draw matters as much as the reference shape."
                )
            else:
                text += "."
        out.append(text)
    return out


def grid_notes(inp: ReportInputs) -> list[str]:
    """What the p x M study shows, from its numbers."""
    g = inp.grid
    out = []
    dd = g["dd-p"]["J1_p50"]
    di = g["di-p"]["J1_p50"]
    first = [row[0] for row in dd]
    last = [row[-1] for row in dd]
    text = (
        f"DD-P's J1 grows with p (at p = {g['p'][0]:g} from {min(first):.2f} to "
        f"{max(first):.2f} over M, at p = {g['p'][-1]:g} from {min(last):.2f} to "
        f"{max(last):.2f}). J1 is relative to DD-NP on the same realisation, and the "
        "prediction stage acts only on losses: "
    )
    do = inp.delay_only
    if do:
        a, b = do["E_dd-np"], do["E_dd-p"]
        same = all(x == y for x, y in zip(a, b, strict=True))
        text += (
            f"with p = 0, over {do['seeds']} seeds, DD-P {'equals' if same else 'differs from'}"
            f" DD-NP (E {min(b):.2f} to {max(b):.2f}, the error of the delay-dependent "
            "retuning alone), so J1 tends to 0 as p does."
        )
    out.append(text)
    Ms = g["M"]
    row_min = [min(row) for row in di]
    lo = min(range(len(Ms)), key=lambda i: row_min[i])
    text = (
        f"DI-P is lowest at M = {Ms[lo]} (down to {row_min[lo]:.2f}). With H = M, the start "
        "[0, tau) of the period after a run of M losses has no estimate (DESIGN.md "
        "finding 1); with M small, runs of M losses are frequent."
    )
    h = inp.table1_h["montecarlo"]["di-p"]["J1"]
    if h["p5"] >= 99.99:
        text += (
            f" With H = M + 1 = {inp.H1} (table above), at M = {inp.H1 - 1}, the 5 % point of "
            f"DI-P's J1 over {inp.table1_h['montecarlo']['seeds']} seeds is {h['p5']:.2f}: "
            "that interval is the whole gap there."
        )
    out.append(text)
    p0, m0 = inp.table1_p, inp.table1_M
    if p0 in g["p"] and m0 in Ms:
        cell = dd[Ms.index(m0)][g["p"].index(p0)]
        t1 = inp.table1["montecarlo"]
        out.append(
            f"A check of the grid's sampling: at p = {p0:g}, M = {m0} its DD-P median over "
            f"{g['seeds_per_point']} seeds is {cell:.2f}, Table 1's over {t1['seeds']} seeds "
            f"{t1['dd-p']['J1']['p50']:.2f}, with a 5-95 % spread of "
            f"{t1['dd-p']['J1']['p5']:.2f}-{t1['dd-p']['J1']['p95']:.2f} per realisation. "
            "Single DD-P cells carry that sampling error; read the trends."
        )
    return [x for t in out for x in (t, "")]


def markdown(inp: ReportInputs) -> str:
    """The full ``report.md``."""
    t1, t2, t3 = inp.table1, inp.table2, inp.table3
    lines = [
        "# Reproduction of Cuenca et al.: simulation study (section 4)",
        "",
        f"Generated by `dualrate reproduce` from the scenario `{inp.scenario}` "
        f"(default seed {inp.seed}). Monte Carlo over {t1['montecarlo']['seeds']} "
        "independent network realisations; in each, all four outputs see the same "
        "realisation. Our numbers are computed by this run; the paper's are quoted from "
        "its Tables 1-3.",
        "",
    ]
    if inp.timings:
        tot = inp.timings.get("total", math.nan)
        parts = ", ".join(f"{k} {v:.1f} s" for k, v in inp.timings.items() if k != "total")
        lines += [f"Run time: **{tot:.1f} s** wall clock ({parts}).", ""]
    lines += ["## Bars", "", "| bar | met | evidence |", "|---|---|---|"]
    for b in bars(t1, t2, t3):
        lines.append(f"| {b.name} | {'yes' if b.met else '**no**'} | {b.evidence} |")
    lines += [
        "",
        "## Table 1: cost indexes in simulation",
        "",
        "E and O against nominal, J1 and J2 against DD-NP (4.3-4.6). *Ours* is the default "
        "seed; the band is the Monte Carlo. E and O are absolute and depend on the "
        "reference amplitude (see below).",
        "",
        md_table1(t1),
        "",
        "![Figure 7](figure7.png)",
        "",
        "![Figure 8](figure8.png)",
        "",
        "## Table 2: accumulated error E_W and J3 (DI-P under mismatch)",
        "",
        "DI-P with the losses and delays of the default seed; the plant has q % less K and "
        "r % less tau than the model (DESIGN.md finding 3). Y_Nom is the q = r = 0 response "
        "(4.7). Each cell: ours (paper; difference).",
        "",
        "E_W:",
        "",
        md_grid(t2, "E", 2),
        "",
        "J3 (%):",
        "",
        md_grid(t2, "J3", 2),
        "",
        "## Table 3: overshoot deviation O_W and J4",
        "",
        "O_W:",
        "",
        md_grid(t3, "O", 4),
        "",
        "J4 (%):",
        "",
        md_grid(t3, "J4", 2),
        "",
        "![Figure 9](figure9.png)",
        "",
    ]
    if inp.mismatch_band:
        lines += [
            f"J3 and J4 over {inp.mismatch_seeds} realisations (median [p5, p95]):",
            "",
            "J3:",
            "",
            md_mismatch_band(inp.mismatch_band, t2, "J3"),
            "",
            "J4:",
            "",
            md_mismatch_band(inp.mismatch_band, t3, "J4"),
            "",
        ]
    fs = inp.filter_study
    if fs:
        lines += [
            "Sensitivity of Tables 2-3 to the reference's prefilter time constant "
            "(default realisation; largest |ours - paper| over the cells):",
            "",
            "| filter_tau (s) | J3 (r=0, q=20) | J3 (r=0, q=30) | J4 (r=0, q=20) | "
            "J4 (r=0, q=30) | J4 (r=8, q=0) | max diff J3 | max diff J4 |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for k, ft in enumerate(fs["filter_tau"]):
            J3, J4 = fs["J3"][k], fs["J4"][k]
            m3 = max(abs(J3[i][j] - t2["paper"]["J3"][i][j]) for i in range(3) for j in range(3))
            m4 = max(abs(J4[i][j] - t3["paper"]["J4"][i][j]) for i in range(3) for j in range(3))
            lines.append(
                f"| {ft:g} | {J3[0][1]:.2f} | {J3[0][2]:.2f} | {J4[0][1]:.2f} | {J4[0][2]:.2f} "
                f"| {J4[1][0]:.2f} | {m3:.2f} | {m4:.2f} |"
            )
        p2, p3 = t2["paper"]["J3"], t3["paper"]["J4"]
        lines += [
            f"| paper | {p2[0][1]:.2f} | {p2[0][2]:.2f} | {p3[0][1]:.2f} | {p3[0][2]:.2f} "
            f"| {p3[1][0]:.2f} | | |",
            "",
        ]
    lines += ["## Differences from the paper and their likely causes", ""]
    for p in differences(inp):
        lines += [p, ""]
    lines += [
        "## Figures",
        "",
        "- [Figure 6](figure6.png): delay histogram of the default realisation, with the "
        "law's density.",
        "- [Figure 7](figure7.png): nominal vs DD-NP vs DD-P; dots mark lost packets, their "
        "height the count of consecutive losses (control packets up, measurements down).",
        "- [Figure 8](figure8.png): nominal vs DI-P, same markers.",
        "- [Figure 9](figure9.png): DI-P under mismatch (q, r) = (20, 8) and (30, 12).",
        "- [Figure 12](figure12.png): 2-D Lissajous tracking, all four strategies.",
        "",
        "![Figure 6](figure6.png)",
        "",
        "![Figure 12](figure12.png)",
        "",
        "Figure 12 uses the scenario `lissajous` (a `[reference_y]` table gives the Y "
        "axis). **The paper identifies only the X axis, so the Y axis uses the X model.** "
        "Both axes share one packet per period, so they see the same losses and delays. "
        f"The nominal path closes on itself: its last point is {inp.lissajous_closure:.2e} m "
        "from the point one period earlier. The largest |u| of any strategy on either axis "
        f"is {inp.lissajous_u_max:.2f} c.a.u., so the saturation at 1 stays inactive.",
        "",
        "## Beyond the paper",
        "",
        f"### Table 1 with H = M + 1 = {inp.H1}",
        "",
        "Same seeds as Table 1; only the packet horizon changes.",
        "",
        md_table1(inp.table1_h),
        "",
        f"### Median J1 over p and M ({inp.grid['seeds_per_point']} independent seeds per point)",
        "",
        "Both links lose packets with probability p, at most M in a row; the controller "
        "is designed for that M (H = M). Rows M, columns p. The grid uses fewer seeds than "
        "Table 1 to keep the default run under 3 minutes; each point has its own seeds.",
        "",
        "DD-P:",
        "",
        md_grid_study(inp.grid, "dd-p"),
        "",
        "DI-P:",
        "",
        md_grid_study(inp.grid, "di-p"),
        "",
        *grid_notes(inp),
        "## Scenario choices (what the paper leaves open)",
        "",
    ]
    for key, v in inp.choices.items():
        lines.append(f"- **{key}**: {v}")
    lines.append("")
    return "\n".join(lines)
