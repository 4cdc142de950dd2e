"""The paired verdict as a paper cites it: the Compare page's forest plot as a figure, and the
comparison as a LaTeX table whose caption is the verdict's sentence. Both are drawn from
``GET /api/compare``'s answer, so the figure, the table and the page say the same numbers."""

from __future__ import annotations

import matplotlib.pyplot as plt

from .export import FIT_BEGIN, FIT_END, STYLE, Figure, latex_escape
from .paper import width_inches

HEADER = ["row", "seed", "mean", "low", "high", "over"]


def _rows(c: dict) -> list[list]:
    """Same-seed pairs (over episodes), then A - B (over seeds, or episodes with one run a side)."""
    rows = [
        ["pair", p["seed"], p["difference"]["mean"], p["difference"]["low"],
         p["difference"]["high"], "episodes"]
        for p in sorted(c["pairs"], key=lambda p: p["seed"])
    ]  # fmt: skip
    d = c["difference"]
    rows.append(["A - B", "", d["mean"], d["low"], d["high"], d["over"]])
    return rows


def _names(c: dict, names: tuple[str, str] | None) -> tuple[str, str]:
    """A and B as a figure names them: the paper's short names where given, else as compared."""
    given = names or ("", "")
    return given[0] or c["a"]["label"], given[1] or c["b"]["label"]


METRIC_NAMES = {"spl": "SPL", "sr": "SR", "sna": "SNA", "softspl": "SoftSPL"}


def paired_figure(c: dict, width: str = "column", names: tuple[str, str] | None = None) -> Figure:
    """Each same-seed pair's difference with its 95 % interval, A - B below them (a diamond),
    zero and the equivalence band ±margin shaded: the page's forest plot. Its caption says
    the verdict, the intervals and the band."""
    rows = _rows(c)
    metric = METRIC_NAMES[c["metric"]]
    name_a, name_b = _names(c, names)
    with plt.rc_context(STYLE):
        height = 0.55 + 0.17 * len(rows)
        fig, ax = plt.subplots(figsize=(width_inches(width), height), layout="constrained")
        ax.axvspan(-c["margin"], c["margin"], color="0.9", lw=0)
        ax.axvline(0, color="0.4", lw=0.6, ls="--")
        for i, (kind, _, mean, low, high, _over) in enumerate(rows):
            y = len(rows) - 1 - i
            last = kind == "A - B"
            ax.plot([low, high], [y, y], color="k", lw=1.4 if last else 0.8)
            ax.plot([mean], [y], marker="D" if last else "o", ms=4 if last else 2.5, color="k")
        labels = [f"seed {r[1]}" for r in rows[:-1]]
        over = "seeds" if c["difference"]["over"] == "seeds" else "episodes"
        labels.append(f"{name_a} − {name_b}\n({c['n_a']} vs {c['n_b']} runs)")
        ax.set_yticks(range(len(rows))[::-1], labels)
        ax.set_ylim(-0.7, len(rows) - 0.4)  # the verdict's row clear of the axis
        ax.set_xlabel(f"{c['split']} {metric} difference (points)")
        ax.spines["left"].set_visible(False)
        ax.tick_params(axis="y", length=0)
    caption = (
        f"{c['split']} {metric} of {name_a} minus {name_b}, in points: each same-seed pair's "
        f"difference with its 95 % interval over episodes, then {name_a} − {name_b} (diamond) "
        f"with its 95 % interval over {over}; dashed: zero; shaded: the equivalence margin "
        f"±{c['margin']:g}. {c['sentence']}."
    )
    return Figure(fig, HEADER, rows, caption)


def _number(value: float | None, digits: str = ".2g") -> str:
    return "--" if value is None else f"{value:{digits}}"


def paired_latex(c: dict, label: str = "tab:paired", names: tuple[str, str] | None = None) -> str:
    """A booktabs table: each same-seed pair, then A - B with its tests, fitted to the column;
    the caption is the verdict's sentence."""
    name_a, name_b = _names(c, names)
    lines = [
        "% requires \\usepackage{booktabs,graphicx}",
        "\\begin{table}[t]",
        "\\centering",
        "\\small",
        FIT_BEGIN,
        "\\begin{tabular}{lrl}",
        "\\toprule",
        "& difference [95\\,\\% CI] & over \\\\",
        "\\midrule",
    ]
    for kind, seed, mean, low, high, over in _rows(c):
        name = f"seed {seed}" if kind == "pair" else latex_escape(f"{name_a} − {name_b}")
        if kind != "pair":
            lines.append("\\midrule")
        numbers = latex_escape(f"{mean:+.1f} [{low:.1f}, {high:.1f}]".replace("-", "−"))
        lines.append(f"{name} & {numbers} & {over} \\\\")
    tests = [
        f"Welch $p$ & {_number(c['p'])} & unadjusted, one claim \\\\",
        f"permutation $p$ & {_number(c.get('p_permutation'))} & "
        + (f"{c['permutation']['relabellings']:,} relabellings" if c.get("permutation") else "")
        + " \\\\",
        f"Mann-Whitney $p$ & {_number(c.get('p_mann_whitney'))} & \\\\",
        f"TOST $p$ (±{c['margin']:g}) & {_number(c['p_equivalence'])} & \\\\".replace(
            "±", "$\\pm$"
        ),
    ]
    lines += ["\\midrule", *tests, "\\bottomrule", "\\end{tabular}" + FIT_END]
    lines.append(f"\\caption{{{latex_escape(c['sentence'])}.}}")
    lines += [f"\\label{{{label}}}", "\\end{table}", ""]
    return "\n".join(lines)
