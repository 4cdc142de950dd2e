"""Paper-ready figures (matplotlib: vector, serif, one- or two-column sizes) and tables.

Every figure comes with the CSV of exactly what it draws; tables come as LaTeX (booktabs) and
CSV with the numbers the API returns.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from trainer.tracking import SERIES_COLOURS  # noqa: E402

from .aggregate import curves, groups, learns_betas, run_labels  # noqa: E402
from .models import Run  # noqa: E402
from .store import Store  # noqa: E402

WIDTHS = {"one": 3.3, "two": 6.9}  # inches: a column and a page of a two-column paper
FORMATS = {"pdf": "application/pdf", "svg": "image/svg+xml", "png": "image/png"}
STYLE = {
    "font.family": "serif",
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "pdf.fonttype": 42,  # embed TrueType: text stays text in the PDF
    "svg.fonttype": "none",
    "svg.hashsalt": "avnav",  # fixed ids in the SVG, with UNDATED: the same figure, the same bytes
    "savefig.bbox": "tight",
}
# No creation date in the file: a figure drawn again from the same runs is the same bytes, so a
# committed figure only shows as changed when what it draws has changed.
UNDATED = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}
AXIS_LABEL = {"update": "PPO update", "env_steps": "frames"}
# How a figure names a logged key (titles and y labels); others read as "prefix name".
_PREFIX = {"train": "training", "val": "val", "test": "test", "ppo": "PPO", "loss": "loss"}
_NAME = {
    "spl": "SPL", "sr": "SR", "success": "SR", "sna": "SNA", "softspl": "SoftSPL",
    "return": "return", "episodes": "episodes", "fps": "frames/s", "approx_kl": "approx. KL",
    "clip_fraction": "clip fraction", "explained_variance": "explained variance", "lr": "lr",
    "beta_v": r"$\beta_v$", "beta_a": r"$\beta_a$",
}  # fmt: skip
BETA_COLOURS = [
    tuple(c / 255 for c in SERIES_COLOURS[k]) for k in ("fusion/beta_v", "fusion/beta_a")
]
BETA_LABEL = {"fusion/beta_v": r"$\beta_v$ (vision)", "fusion/beta_a": r"$\beta_a$ (audio)"}


def key_label(key: str) -> str:
    """'val/spl' -> 'val SPL', 'train/return' -> 'training return', 'loss/value' -> 'value loss'."""
    prefix, _, name = key.rpartition("/")
    if prefix == "loss":
        return f"{name} loss"
    if prefix in ("perf", "fusion"):
        return _NAME.get(name, name)
    first = _PREFIX.get(prefix, prefix.replace("/", " "))
    return f"{first} {_NAME.get(name, name.replace('_', ' '))}".strip()


class Figure:
    """A rendered figure and the rows behind it."""

    def __init__(self, fig, header: list[str], rows: list[list]):
        self.fig, self.header, self.rows = fig, header, rows

    def render(self, fmt: str) -> bytes:
        if fmt == "csv":
            return to_csv(self.header, self.rows)
        buf = io.BytesIO()
        # Font embedding (pdf.fonttype, svg.fonttype) is read when saving, not when drawing.
        with plt.rc_context(STYLE):
            self.fig.savefig(buf, format=fmt, dpi=300, metadata=UNDATED.get(fmt))
        plt.close(self.fig)
        return buf.getvalue()


def to_csv(header: list[str], rows: list[list]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue().encode()


LINE_STYLES = ("-", "--", "-.", (0, (1, 1)), (0, (5, 1, 1, 1, 1, 1)))
COLOURS = [f"C{i}" for i in range(10)]  # matplotlib's default cycle


def _by_label(chosen: dict[str, object], label: str, choices) -> object:
    """The same colour or line style for a group in every panel: its label's, given in order
    of first appearance (each panel's own cycle would restart and skip absent groups)."""
    return chosen.setdefault(label, choices[len(chosen) % len(choices)])


def _band_plot(ax, group: dict, label: str | None, colour=None, style="-") -> bool:
    """The group's mean, and its band where it has two runs or more; whether a band was drawn."""
    # A step no run reached is None in the API's curves: NaN here, a gap in the line.
    x, mean, n = np.array(group["x"]), np.array(group["mean"], dtype=float), np.array(group["n"])
    marker = "o" if len(x) == 1 else None  # a series of one point is still seen
    (line,) = ax.plot(x, mean, lw=1.2, label=label, color=colour, ls=style, marker=marker)
    several = n >= 2
    if several.any():
        lower = np.where(several, np.array(group["lower"], dtype=float), mean)
        upper = np.where(several, np.array(group["upper"], dtype=float), mean)
        ax.fill_between(x, lower, upper, color=line.get_color(), alpha=0.2, lw=0)
    return bool(several.any())


def _legend(fig, handles: list, width: str) -> None:
    """One legend below the panels, outside the data, in as many columns as the width takes."""
    if handles:
        ncols = min(len(handles), 2 if width == "one" else 3)
        fig.legend(handles=handles, loc="outside lower center", ncols=ncols, frameon=False)


def _rows(group: dict, series: str, extra: list) -> list[list]:
    return [
        [*extra, group["label"], series, x, m, lo, hi, n]
        for x, m, lo, hi, n in zip(
            group["x"], group["mean"], group["lower"], group["upper"], group["n"], strict=True
        )
    ]


CURVE_HEADER = ["panel", "group", "series", "step", "mean", "lower", "upper", "n_runs"]


def ema(values, weight: float, x=None) -> list[float | None]:
    """Debiased exponential moving average, as the dashboard draws it (series.ts ``ema``):
    ``weight`` in [0, 1), 0 leaves the values as they are; gaps (None / NaN) stay gaps and do
    not reset the average. With ``x`` the average runs by x: a point ``dx`` after the previous
    one decays it by ``weight ** (dx / step)``, ``step`` the median spacing of the finite
    points, so uneven val checks are smoothed by distance (even spacing: the same numbers)."""
    w = min(max(weight, 0.0), 0.999)
    if w == 0:
        return list(values)
    xs = list(range(len(values))) if x is None else list(x)
    finite = [v is not None and bool(np.isfinite(v)) for v in values]
    step = _median_spacing([xi for xi, ok in zip(xs, finite, strict=True) if ok])
    out: list[float | None] = []
    last = norm = 0.0
    prev = None
    for xi, v, ok in zip(xs, values, finite, strict=True):
        if not ok:
            out.append(None)
            continue
        d = w if prev is None else w ** ((xi - prev) / step)
        last = last * d + (1 - d) * v
        norm = norm * d + (1 - d)
        prev = xi
        out.append(last / norm)
    return out


def _median_spacing(xs: list) -> float:
    gaps = [b - a for a, b in zip(xs, xs[1:], strict=False) if b > a]
    return float(np.median(gaps)) if gaps else 1.0


def smoothed(group: dict, weight: float) -> dict:
    """A curve group with the dashboard's smoothing applied to its mean and both band edges
    (what a Compare page shows is what its export draws)."""
    if not weight:
        return group
    return {**group, **{k: ema(group[k], weight) for k in ("mean", "lower", "upper")}}


def _smoothing_note(weight: float) -> str:
    return f"EMA smoothing {weight:.2f} (debiased)" if weight else ""


@dataclass(frozen=True)
class PlotView:
    """What a Compare chart shows besides its data, so that its export draws the same: one
    curve per run or seed groups, the x range it is zoomed to, its y range and y scale."""

    per_run: bool = False
    x_range: tuple[float | None, float | None] = (None, None)
    y_range: tuple[float | None, float | None] = (None, None)
    y_log: bool = False

    def apply(self, ax) -> None:
        if self.y_log:
            ax.set_yscale("log")
        if any(v is not None for v in self.x_range):
            ax.set_xlim(*self.x_range)
        if any(v is not None for v in self.y_range):
            ax.set_ylim(*self.y_range)


def _curve_groups(store: Store, runs: list[Run], key: str, axis: str, band: str, per_run: bool):
    """The groups of ``key`` as the Compare page draws them: seed groups (mean and band), or
    one curve per run labelled as the page labels it."""
    if not per_run:
        data = curves(store, runs, key, axis, band)
        return data["groups"], data["band_meaning"]
    labels = run_labels(runs)
    out = []
    for run in runs:
        for g in curves(store, [run], key, axis, band)["groups"]:
            out.append({**g, "label": labels[run.id]})
    return out, ""


def curves_figure(
    store: Store,
    runs: list[Run],
    keys: list[str],
    axis: str,
    band: str,
    width: str,
    smooth: float = 0.0,
    view: PlotView = PlotView(),
    where: str = "",
) -> Figure:
    """Training curves, one panel per key: each group's mean with its seed band, or one curve
    per run (``view``), smoothed as on the Compare page with ``smooth``, in the page's ranges.
    ``where`` follows each panel's title (e.g. "unheard sounds" when the runs share them)."""
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(
            1, len(keys), figsize=(WIDTHS[width], 2.0), squeeze=False, layout="constrained"
        )
        rows: list[list] = []
        meaning, banded, colours = "", False, {}
        for ax, key in zip(axes[0], keys, strict=True):
            found, meaning = _curve_groups(store, runs, key, axis, band, view.per_run)
            for g in (smoothed(g, smooth) for g in found):
                colour = _by_label(colours, g["label"], COLOURS)
                banded |= _band_plot(ax, g, g["label"], colour)
                rows += _rows(g, key, [key])
            ax.set_title(f"{key_label(key)}, {where}" if where else key_label(key))
            ax.set_xlabel(AXIS_LABEL[axis])
            ax.set_ylabel(key_label(key))
            view.apply(ax)
        handles = [plt.Line2D([], [], color=c, lw=1.2, label=g) for g, c in colours.items()]
        _legend(fig, handles, width)
        notes = [f"shaded: {meaning}"] if banded else []  # a band only over two runs or more
        notes += [_smoothing_note(smooth)] if smooth else []
        if notes:
            fig.suptitle("; ".join(notes), fontsize=6)
    return Figure(fig, CURVE_HEADER, rows)


def beta_figure(
    store: Store, runs: list[Run], axis: str, band: str, width: str, smooth: float = 0.0
) -> Figure:
    """beta_v and beta_a over training, one panel per dataset (the paper's modality figure)."""
    crfn = [r for r in runs if learns_betas(r.config)]
    if not crfn:
        raise ValueError(
            "runs: none of these runs learns beta_v, beta_a (only CRFN's fusion controller does)"
        )
    datasets = sorted({r.dataset for r in crfn})
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(
            1, len(datasets), figsize=(WIDTHS[width], 2.0), squeeze=False, layout="constrained"
        )
        rows: list[list] = []
        styles: dict[str, object] = {}
        for ax, dataset in zip(axes[0], datasets, strict=True):
            mine = [r for r in crfn if r.dataset == dataset]
            # Colour says which weight (as on the dashboard), line style which group.
            for key, colour in zip(("fusion/beta_v", "fusion/beta_a"), BETA_COLOURS, strict=True):
                data = curves(store, mine, key, axis, band)
                for g in (smoothed(g, smooth) for g in data["groups"]):
                    _band_plot(ax, g, None, colour, _by_label(styles, g["label"], LINE_STYLES))
                    rows += _rows(g, key, [dataset])
            inits = sorted({r.config.get("beta_init") for r in mine})
            for b in inits:
                ax.axhline(b, color="grey", lw=0.6, ls=":")
            ax.set_title(f"Modality weights ({dataset})")
            ax.set_xlabel(AXIS_LABEL[axis])
            ax.set_ylabel("modality weight")
        handles = [
            plt.Line2D([], [], color=c, lw=1.2, label=BETA_LABEL[k])
            for k, c in zip(("fusion/beta_v", "fusion/beta_a"), BETA_COLOURS, strict=True)
        ]
        if len(styles) > 1:
            handles += [
                plt.Line2D([], [], color="0.3", lw=1.2, ls=ls, label=g) for g, ls in styles.items()
            ]
        handles.append(plt.Line2D([], [], color="grey", lw=0.6, ls=":", label=r"initial $\beta$"))
        _legend(fig, handles, width)
        if smooth:
            fig.suptitle(_smoothing_note(smooth), fontsize=6)
    return Figure(fig, CURVE_HEADER, rows)


def trajectory_grid(
    store: Store, runs: list[Run], episode_ids: list[str], split: str, sounds: str, width: str
) -> Figure:
    """The same episodes (rows) walked by each run (columns); SPL in each title."""
    from trainer.sim import resolve_dataset, top_down_map

    from .queries import same_episode

    found = {e: same_episode(store, [r.id for r in runs], e, split, sounds) for e in episode_ids}
    found = {e: by_run for e, by_run in found.items() if any(by_run.values())}
    if not found:
        raise ValueError("episodes: none of these runs has evaluated those episodes")
    labels = {g_run.id: g.label for g in groups(runs) for g_run in g.runs}
    cols, nrows = len(runs), len(found)
    size = WIDTHS[width] / cols
    rows: list[list] = []
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(
            nrows, cols, figsize=(WIDTHS[width], size * nrows + 0.3), squeeze=False,
            layout="constrained",
        )  # fmt: skip
        for i, (episode_id, by_run) in enumerate(found.items()):
            for j, run in enumerate(runs):
                ax = axes[i][j]
                ax.axis("off")
                e = by_run.get(run.id)
                if e is None:
                    ax.set_title(f"{labels[run.id]}: not evaluated")
                    continue
                scene = resolve_dataset(run.dataset).scene(e.scene_id)
                ax.imshow(top_down_map(scene, e.trajectory, e.shortest_path))
                ax.set_title(f"{labels[run.id]}\nepisode {episode_id}, SPL {e.spl:.2f}")
                rows += [
                    [episode_id, run.id, labels[run.id], e.spl, e.success, t, *p[:2]]
                    for t, p in enumerate(e.trajectory)
                ]
    header = ["episode_id", "run", "method", "spl", "success", "t", "x", "y"]
    return Figure(fig, header, rows)


# ---- tables --------------------------------------------------------------------------------


# LaTeX's special characters, then the few non-ASCII ones our labels use (pdflatex's default
# input encoding has no glyphs for them outside math).
_LATEX = {
    "\\": "\\textbackslash{}", "&": "\\&", "%": "\\%", "$": "\\$", "#": "\\#", "_": "\\_",
    "{": "\\{", "}": "\\}", "~": "\\textasciitilde{}", "^": "\\textasciicircum{}",
    "β": "$\\beta$", "±": "$\\pm$", "−": "$-$", "†": "$^\\dagger$", "·": "$\\cdot$",
}  # fmt: skip
METRICS = (("spl", "SPL"), ("success", "SR"), ("sna", "SNA"))
SOUNDS = ("heard", "unheard")


def latex_escape(text: str) -> str:
    """Plain text as LaTeX that pdflatex sets as written."""
    return "".join(_LATEX.get(ch, ch) for ch in text)


def _best(table: dict) -> dict[tuple[str, str], float]:
    """Per column, the best mean as printed (one decimal): those cells are set in bold."""
    best: dict[tuple[str, str], float] = {}
    for row in table["rows"]:
        for sounds, cell in row["cells"].items():
            for metric, _ in METRICS:
                if cell[metric] is None:  # not measured (a run trained elsewhere): no best
                    continue
                shown = round(cell[metric], 1)
                best[(sounds, metric)] = max(best.get((sounds, metric), shown), shown)
    return best


def _cell(cell: dict | None, metric: str, best: float | None) -> str:
    if cell is None or cell[metric] is None:  # None: a run of it did not measure the metric
        return "--"
    mean = f"{cell[metric]:.1f}"
    if best is not None and round(cell[metric], 1) == best:
        mean = f"\\textbf{{{mean}}}"
    one_seed = "$^\\dagger$" if cell["n"] == 1 else ""  # the interval is over episodes
    return f"{mean} $\\pm$ {cell[metric + '_ci95']:.1f}{one_seed}"


def _caption(table: dict) -> str:
    """Which split, checkpoint, draws, runs and interval the numbers are (plain text)."""
    cells = [c for row in table["rows"] for c in row["cells"].values()]
    runs = sorted({c["n"] for c in cells})
    episodes = sorted({e for c in cells for e in c["episodes"]})
    draws = sorted({d for c in cells for d in c["draws"]})
    text = (
        f"Results in percent: {table['protocol']} ({'/'.join(map(str, episodes))} episodes, "
        f"{'/'.join(map(str, draws))} draws); mean over "
        f"{'/'.join(map(str, runs))} seed{'' if runs == [1] else 's'} (n) with its "
        f"{table['interval']}; "
        "best mean per column in bold"
    )
    if 1 in runs:
        text += "; † one seed: the interval is over episodes"
    return text


def table_latex(table: dict, caption: str = "", label: str = "tab:results") -> str:
    """Table 1 layout: Heard and Unheard groups of SPL / SR / SNA (booktabs), every text
    escaped, the best mean of each column in bold, a ``\\label`` to cite it by."""
    best = _best(table)
    lines = [
        "% requires \\usepackage{booktabs}",
        "\\begin{table}[t]",
        "\\centering",
        "\\begin{tabular}{lcccccc}",
        "\\toprule",
        " & \\multicolumn{3}{c}{Heard} & \\multicolumn{3}{c}{Unheard} \\\\",
        "\\cmidrule(lr){2-4} \\cmidrule(lr){5-7}",
        "Method & SPL & SR & SNA & SPL & SR & SNA \\\\",
        "\\midrule",
    ]
    for row in table["rows"]:
        cells = [
            _cell(row["cells"].get(s), m, best.get((s, m))) for s in SOUNDS for m, _ in METRICS
        ]
        lines.append(" & ".join([latex_escape(row["label"]), *cells]) + " \\\\")
    text = f"{caption}. {_caption(table)}." if caption else f"{_caption(table)}."
    lines += [
        "\\bottomrule",
        "\\end{tabular}",
        f"\\caption{{{latex_escape(text)}}}",
        f"\\label{{{label}}}",
        "\\end{table}",
    ]
    return "\n".join(lines) + "\n"


def table_csv(table: dict) -> bytes:
    header = ["method", "runs"]
    for s in ("heard", "unheard"):
        for m in ("spl", "success", "sna"):
            header += [f"{s}_{m}", f"{s}_{m}_ci95"]
        header += [f"{s}_n_runs", f"{s}_interval_over", f"{s}_episodes", f"{s}_draws"]
    rows = []
    for row in table["rows"]:
        out = [row["label"], " ".join(map(str, row["runs"]))]
        for s in ("heard", "unheard"):
            cell = row["cells"].get(s)
            for m in ("spl", "success", "sna"):
                out += [cell[m], cell[f"{m}_ci95"]] if cell else ["", ""]
            if cell:
                join = " ".join
                out += [cell["n"], cell["over"], join(map(str, cell["episodes"])),
                        join(map(str, cell["draws"]))]  # fmt: skip
            else:
                out += [0, "", "", ""]
        rows.append(out)
    return to_csv(header, rows)
