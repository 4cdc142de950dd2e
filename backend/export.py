"""Paper-ready figures (matplotlib: vector, serif, one- or two-column sizes) and tables.

Every figure comes with the CSV of exactly what it draws; tables come as LaTeX (booktabs) and
CSV with the numbers the API returns.
"""

from __future__ import annotations

import csv
import io

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .aggregate import curves, groups, learns_betas  # noqa: E402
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
    "savefig.bbox": "tight",
}
AXIS_LABEL = {"update": "PPO update", "env_steps": "frames"}


class Figure:
    """A rendered figure and the rows behind it."""

    def __init__(self, fig, header: list[str], rows: list[list]):
        self.fig, self.header, self.rows = fig, header, rows

    def render(self, fmt: str) -> bytes:
        if fmt == "csv":
            return to_csv(self.header, self.rows)
        buf = io.BytesIO()
        self.fig.savefig(buf, format=fmt, dpi=300)
        plt.close(self.fig)
        return buf.getvalue()


def to_csv(header: list[str], rows: list[list]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue().encode()


def _band_plot(ax, group: dict, label: str, colour=None):
    x, mean = np.array(group["x"]), np.array(group["mean"])
    (line,) = ax.plot(x, mean, lw=1.2, label=label, color=colour)
    ax.fill_between(x, group["lower"], group["upper"], color=line.get_color(), alpha=0.2, lw=0)
    return line


def _rows(group: dict, series: str, extra: list) -> list[list]:
    return [
        [*extra, group["label"], series, x, m, lo, hi, n]
        for x, m, lo, hi, n in zip(
            group["x"], group["mean"], group["lower"], group["upper"], group["n"], strict=True
        )
    ]


CURVE_HEADER = ["panel", "group", "series", "step", "mean", "lower", "upper", "n_runs"]


def curves_figure(
    store: Store, runs: list[Run], keys: list[str], axis: str, band: str, width: str
) -> Figure:
    """Training curves, one panel per key, each group's mean with its seed band."""
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(
            1, len(keys), figsize=(WIDTHS[width], 2.0), squeeze=False, layout="constrained"
        )
        rows: list[list] = []
        meaning = ""
        for ax, key in zip(axes[0], keys, strict=True):
            data = curves(store, runs, key, axis, band)
            meaning = data["band_meaning"]
            for g in data["groups"]:
                _band_plot(ax, g, g["label"])
                rows += _rows(g, key, [key])
            ax.set_title(key)
            ax.set_xlabel(AXIS_LABEL[axis])
        axes[0][0].legend(frameon=False)
        fig.suptitle(f"shaded: {meaning}", fontsize=6)
    return Figure(fig, CURVE_HEADER, rows)


def beta_figure(store: Store, runs: list[Run], axis: str, band: str, width: str) -> Figure:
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
        for ax, dataset in zip(axes[0], datasets, strict=True):
            mine = [r for r in crfn if r.dataset == dataset]
            for key, name, colour in (
                ("fusion/beta_v", "β_v", "tab:blue"),
                ("fusion/beta_a", "β_a", "tab:orange"),
            ):
                data = curves(store, mine, key, axis, band)
                many = len(data["groups"]) > 1
                for g in data["groups"]:
                    _band_plot(ax, g, f"{name} {g['label']}" if many else name, colour)
                    rows += _rows(g, key, [dataset])
            inits = sorted({r.config.get("beta_init") for r in mine})
            for b in inits:
                ax.axhline(b, color="grey", lw=0.6, ls="--")
            ax.set_title(dataset)
            ax.set_xlabel(AXIS_LABEL[axis])
            ax.set_ylabel("modality weight")
            ax.legend(frameon=False)
    return Figure(fig, CURVE_HEADER, rows)


def trajectory_grid(
    store: Store, runs: list[Run], episode_ids: list[str], split: str, sounds: str, width: str
) -> Figure:
    """The same episodes (rows) walked by each run (columns); SPL in each title."""
    from trainer.sim.datasets import resolve_dataset
    from trainer.sim.topdown import top_down_map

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


def _cell(cell: dict | None, metric: str) -> str:
    if cell is None:
        return "--"
    one_seed = "$^\\dagger$" if cell["n"] == 1 else ""  # the interval is over episodes
    return f"{cell[metric]:.1f} $\\pm$ {cell[metric + '_ci95']:.1f}{one_seed}"


def _caption(table: dict) -> str:
    """Which split, checkpoint, draws, runs and interval the numbers are (LaTeX-escaped)."""
    cells = [c for row in table["rows"] for c in row["cells"].values()]
    runs = sorted({c["n"] for c in cells})
    episodes = sorted({e for c in cells for e in c["episodes"]})
    draws = sorted({d for c in cells for d in c["draws"]})
    text = (
        f"Results in percent: {table['protocol']} ({'/'.join(map(str, episodes))} episodes, "
        f"{'/'.join(map(str, draws))} draws); mean over "
        f"{'/'.join(map(str, runs))} seeds with its {table['interval']}"
    )
    if 1 in runs:
        text += "; $^\\dagger$ one seed: the interval is over episodes"
    return text.replace("%", "\\%")


def table_latex(table: dict, caption: str = "") -> str:
    """Table 1 layout: Heard and Unheard groups of SPL / SR / SNA (booktabs)."""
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
            _cell(row["cells"].get(s), m)
            for s in ("heard", "unheard")
            for m in ("spl", "success", "sna")
        ]
        label = row["label"].replace("_", "\\_").replace("β", "$\\beta$")
        lines.append(" & ".join([label, *cells]) + " \\\\")
    lines += [
        "\\bottomrule",
        "\\end{tabular}",
        f"\\caption{{{caption + '. ' if caption else ''}{_caption(table)}.}}",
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
