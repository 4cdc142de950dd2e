"""Paper-ready figures (matplotlib: vector, a column or a page wide) and tables.

Every figure comes with the CSV of exactly what it draws and a caption (what its bands,
smoothing and units are: notes stay out of the figure); tables come as LaTeX (booktabs) and
CSV with the numbers the API returns. How they look and name methods: ``backend/paper.py``.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from trainer.tracking import SERIES_COLOURS  # noqa: E402

from .aggregate import curves, groups, learns_betas  # noqa: E402
from .models import Run  # noqa: E402
from .paper import (  # noqa: E402
    STYLE,
    WIDTHS,
    in_percent,
    paper_labels,
    si_tick,
    sounds_of,
    width_inches,
    width_name,
)
from .store import Store  # noqa: E402

__all__ = ["STYLE", "WIDTHS", "Figure", "latex_escape"]  # export_paired draws with these
FORMATS = {"pdf": "application/pdf", "svg": "image/svg+xml", "png": "image/png"}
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
BETA_KEYS = ("fusion/beta_v", "fusion/beta_a")
BETA_COLOURS = [tuple(c / 255 for c in SERIES_COLOURS[k]) for k in BETA_KEYS]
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
    """A rendered figure, the rows behind it and its caption (plain text)."""

    def __init__(self, fig, header: list[str], rows: list[list], caption: str = ""):
        self.fig, self.header, self.rows, self.caption = fig, header, rows, caption

    def render(self, fmt: str) -> bytes:
        if fmt == "csv":
            return to_csv(self.header, self.rows)
        if fmt == "caption":
            return (self.caption + "\n").encode()
        buf = io.BytesIO()
        # Font embedding (pdf.fonttype, svg.fonttype) is read when saving, not when drawing.
        with plt.rc_context(STYLE):
            self.fig.savefig(buf, format=fmt, dpi=300, metadata=UNDATED.get(fmt))
        plt.close(self.fig)
        return buf.getvalue()

    def close(self) -> None:
        plt.close(self.fig)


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


def _smoothing_note(weight: float) -> str:
    return (
        f"EMA smoothing {weight:.2f} (debiased, by x) over each curve's measured points"
        if weight
        else ""
    )


@dataclass(frozen=True)
class PlotView:
    """What a Compare chart shows besides its data, so that its export draws the same: one
    curve per run or seed groups, the x range it is zoomed to, its y range and y scale (in the
    units the page shows: a fraction's range is drawn in percent)."""

    per_run: bool = False
    x_range: tuple[float | None, float | None] = (None, None)
    y_range: tuple[float | None, float | None] = (None, None)
    y_log: bool = False

    def apply(self, ax, scale: float = 1.0) -> None:
        if self.y_log:
            ax.set_yscale("log")
        if any(v is not None for v in self.x_range):
            ax.set_xlim(*self.x_range)
        if any(v is not None for v in self.y_range):
            ax.set_ylim(*(None if v is None else v * scale for v in self.y_range))


# ---- the curves' numbers: measured points, smoothed by x ------------------------------------

CURVE_HEADER = [
    "panel", "sounds", "group", "run", "kind", "series", "step", "value", "smoothed",
    "lower", "upper", "smoothed_lower", "smoothed_upper", "n",
]  # fmt: skip


def _blank(v) -> float | str:
    return "" if v is None else v


def smoothed_group(group: dict, weight: float) -> dict:
    """A curve group of ``aggregate.curves`` with the page's smoothing: each run's measured
    points by x, and the mean and both band edges over the group's measured steps by x."""
    x = group["x"]
    out = {**group, **{f"s_{k}": ema(group[k], weight, x) for k in ("mean", "lower", "upper")}}
    out["series"] = [{**s, "s_y": ema(s["y"], weight, s["x"])} for s in group["series"]]
    return out


def _curve_rows(g: dict, panel: str, sounds, series: str, label: str, per_run: bool) -> list:
    """The CSV rows of one group: its runs' measured points (kind ``run``), then, in groups
    mode, the mean at each measured step over the ``n`` runs measured there (kind ``mean``)."""
    rows = [
        [panel, sounds or "", label, s["run"], "run", series, x, _blank(y), _blank(sy),
         "", "", "", "", 1]
        for s in g["series"]
        for x, y, sy in zip(s["x"], s["y"], s["s_y"], strict=True)
    ]  # fmt: skip
    if not per_run:
        rows += [
            [panel, sounds or "", label, "", "mean", series, x, *map(_blank, values), n]
            for x, n, *values in zip(
                g["x"], g["n"], g["mean"], g["s_mean"], g["lower"], g["upper"], g["s_lower"],
                g["s_upper"], strict=True,
            )
        ]  # fmt: skip
    return rows


def _draw_group(ax, g: dict, colour, style, per_run: bool, scale: float) -> bool:
    """The group's runs (thin lines) or its smoothed mean with the band where two runs or more
    were measured; whether a band was drawn."""

    def arr(values):
        return np.array([np.nan if v is None else v * scale for v in values], dtype=float)

    if per_run:
        for s in g["series"]:
            marker = "o" if len(s["x"]) == 1 else None
            ax.plot(s["x"], arr(s["s_y"]), lw=0.8, color=colour, ls=style, marker=marker, ms=2)
        return False
    x, n = np.array(g["x"]), np.array(g["n"])
    marker = "o" if len(x) == 1 else None  # a series of one point is still seen
    ax.plot(x, arr(g["s_mean"]), lw=1.2, color=colour, ls=style, marker=marker, ms=2)
    several = n >= 2
    if several.any():
        mean = arr(g["s_mean"])
        lower = np.where(several, arr(g["s_lower"]), mean)
        upper = np.where(several, arr(g["s_upper"]), mean)
        ax.fill_between(x, lower, upper, color=colour, alpha=0.2, lw=0)
    return bool(several.any())


# ---- layout ---------------------------------------------------------------------------------


def _panels(count: int, width: str, legend_rows: int):
    """A figure of ``count`` panels, a column or a page wide: two panels a row in a column,
    three on a page, each about 3:2 (never taller than 2.2 in), room for the legend below."""
    inches = width_inches(width)
    ncols = min(count, 2 if width_name(width) == "column" else 3)
    nrows = math.ceil(count / ncols)
    panel = min(max(inches / ncols * 0.62, 1.45), 2.2)
    height = nrows * panel + legend_rows * 0.13 + (0.12 if legend_rows else 0)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(inches, height), squeeze=False, layout="constrained"
    )
    flat = [ax for row in axes for ax in row]
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat[:count]


def _legend_columns(handles: list, width: str) -> int:
    longest = max((len(h.get_label()) for h in handles), default=1)
    room = 48 if width_name(width) == "column" else 110  # characters a legend row holds
    return max(1, min(len(handles), room // (longest + 5)))


def _legend(fig, handles: list, width: str) -> None:
    """One compact legend below the panels, outside the data."""
    if handles:
        ncols = _legend_columns(handles, width)
        fig.legend(handles=handles, loc="outside lower center", ncols=ncols)


def _legend_rows(labels: list[str], width: str) -> int:
    handles = [plt.Line2D([], [], label=label) for label in labels]
    return math.ceil(len(handles) / _legend_columns(handles, width)) if handles else 0


def _style_axes(ax, axis: str) -> None:
    """The x label, and ticks in k / M: as many as the panel's width holds without touching
    ("400k" is four characters at 6.5 pt: three ticks in half a column)."""
    ax.set_xlabel(AXIS_LABEL[axis])
    ax.xaxis.set_major_formatter(FuncFormatter(si_tick))
    inches = ax.figure.get_figwidth() / ax.get_subplotspec().get_gridspec().ncols
    bins = 3 if inches < 2.0 else 5
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(bins, steps=[1, 2, 2.5, 5, 10]))


def _y_label(key: str, percent: bool) -> str:
    return f"{key_label(key)} (%)" if percent else key_label(key)


def _n_note(found: list[dict]) -> str:
    counts = sorted({len(g["runs"]) for g in found})
    if not counts:
        return ""
    seeds = "/".join(map(str, counts))
    return f"{seeds} seed{'s' if counts != [1] else ''} per method"


# ---- figures --------------------------------------------------------------------------------


def _split_by_sounds(runs: list[Run]) -> list[tuple[str | None, list[Run]]]:
    """The runs by sound condition, unheard first: heard and unheard are two tasks, drawn in
    panels of their own (their curves are not comparable)."""
    return [(s, [r for r in runs if r.config.get("sounds") == s]) for s in sounds_of(runs)]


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
    """Training curves, one panel per key and sound condition: each group's mean at its
    measured steps with its seed band, or one curve per run (``view``), smoothed by x as on the
    Compare page with ``smooth``, in the page's ranges. SPL, SR and SNA in percent. ``where``
    (e.g. "unheard sounds") is said in the caption and as the panels' title."""
    by_sounds = _split_by_sounds(runs)
    panels = []  # (key, sounds, groups, labels)
    for key in keys:
        for sounds, mine in by_sounds:
            found = curves(store, mine, key, axis, band)
            names = paper_labels(mine)
            panels.append((key, sounds, found, names))
    labels = list(dict.fromkeys(n[g["label"]] for *_, f, n in panels for g in f["groups"]))
    with plt.rc_context(STYLE):
        fig, axes = _panels(max(len(panels), 1), width, _legend_rows(labels, width))
        rows: list[list] = []
        meanings, banded, colours, seen, percent_any = set(), False, {}, [], False
        for ax, (key, sounds, found, names) in zip(axes, panels, strict=False):
            values = [v for g in found["groups"] for s in g["series"] for v in s["y"]]
            percent = in_percent(key, values)
            percent_any |= percent
            scale = 100.0 if percent else 1.0
            for g in (smoothed_group(g, smooth) for g in found["groups"]):
                label = names[g["label"]]
                colour = _by_label(colours, label, COLOURS)
                banded |= _draw_group(ax, g, colour, "-", view.per_run, scale)
                rows += _curve_rows(g, key, sounds, key, label, view.per_run)
                seen.append(g)
            meanings.add(found["band_meaning"])
            title = where or (f"{sounds} sounds" if sounds and len(by_sounds) > 1 else "")
            if title:
                ax.set_title(title)
            _style_axes(ax, axis)
            ax.set_ylabel(_y_label(key, percent))
            view.apply(ax, scale)
        handles = [plt.Line2D([], [], color=c, lw=1.2, label=g) for g, c in colours.items()]
        _legend(fig, handles, width)
    caption = _curves_caption(keys, axis, by_sounds, where, seen, view, banded, meanings,
                              smooth, percent_any)  # fmt: skip
    return Figure(fig, CURVE_HEADER, rows, caption)


def _plain(text: str) -> str:
    """A label as a caption's plain text says it (no mathtext)."""
    return text.replace(r"$\beta_v$", "β_v").replace(r"$\beta_a$", "β_a")


def _band_note(meanings: set[str], percent: bool) -> str:
    """What the shading is, once: "cut at [0, 1]" (a fraction's band) said for those keys."""
    cut = any(m.endswith(", cut at [0, 1]") for m in meanings)
    base = sorted({m.removesuffix(", cut at [0, 1]") for m in meanings})
    where = "[0, 100] %" if percent else "[0, 1]"
    several = len(meanings) > 1
    return "; ".join(base) + (f", cut at {where}" + (" for a fraction" if several else "")
                              if cut else "")  # fmt: skip


def _curves_caption(keys, axis, by_sounds, where, seen, view, banded, meanings, smooth, pct):
    what = ", ".join(_plain(key_label(k)) for k in keys)
    conditions = " and ".join(f"{s} sounds" for s, _ in by_sounds if s)
    text = [f"{what} against {AXIS_LABEL[axis]}" + (f", {where or conditions}" if
                                                     where or conditions else "")]  # fmt: skip
    if view.per_run:
        text.append("one line per run, coloured by method")
    else:
        text.append("mean over each method's runs measured at a step " + f"({_n_note(seen)})")
    if banded:
        text.append(f"shaded: {_band_note(meanings, pct)}")
    if smooth:
        text.append(_smoothing_note(smooth) + (", band edges alike" if banded else ""))
    if pct:
        text.append("SPL, SR and SNA in %")
    return "; ".join(text) + "."


def beta_figure(
    store: Store, runs: list[Run], axis: str, band: str, width: str, smooth: float = 0.0
) -> Figure:
    """beta_v and beta_a over training (the paper's modality figure): one panel per sound
    condition (and dataset), colour for the weight, line style for the method where a panel
    has more than one."""
    crfn = [r for r in runs if learns_betas(r.config)]
    if not crfn:
        raise ValueError(
            "runs: none of these runs learns beta_v, beta_a (only CRFN's fusion controller does)"
        )
    datasets = sorted({r.dataset for r in crfn})
    panels = [
        (dataset, sounds, mine)
        for dataset in datasets
        for sounds, mine in _split_by_sounds([r for r in crfn if r.dataset == dataset])
    ]
    many = len({paper_labels(m)[g.label] for *_, m in panels for g in groups(m)}) > 1
    with plt.rc_context(STYLE):
        legend = [*BETA_LABEL.values(), "initial β"]
        fig, axes = _panels(len(panels), width, _legend_rows(legend, width) + many)
        rows: list[list] = []
        styles: dict[str, object] = {}
        meanings, seen, banded = set(), [], False
        for ax, (dataset, sounds, mine) in zip(axes, panels, strict=True):
            names = paper_labels(mine)
            # Colour says which weight (as on the dashboard), line style which method.
            for key, colour in zip(BETA_KEYS, BETA_COLOURS, strict=True):
                found = curves(store, mine, key, axis, band)
                meanings.add(found["band_meaning"])
                for g in (smoothed_group(g, smooth) for g in found["groups"]):
                    label = names[g["label"]]
                    style = _by_label(styles, label, LINE_STYLES)
                    banded |= _draw_group(ax, g, colour, style, False, 1.0)
                    rows += _curve_rows(g, dataset, sounds, key, label, False)
                    seen.append(g)
            for b in sorted({r.config.get("beta_init") for r in mine}):
                ax.axhline(b, color="grey", lw=0.6, ls=":")
            where = [f"{sounds} sounds" if sounds else "", dataset if len(datasets) > 1 else ""]
            ax.set_title(", ".join(w for w in where if w))
            _style_axes(ax, axis)
            ax.set_ylabel("modality weight")
        handles = [
            plt.Line2D([], [], color=c, lw=1.2, label=BETA_LABEL[k])
            for k, c in zip(BETA_KEYS, BETA_COLOURS, strict=True)
        ]
        if len(styles) > 1:
            handles += [
                plt.Line2D([], [], color="0.3", lw=1.2, ls=ls, label=g) for g, ls in styles.items()
            ]
        handles.append(plt.Line2D([], [], color="grey", lw=0.6, ls=":", label=r"initial $\beta$"))
        _legend(fig, handles, width)
    inits = sorted({r.config.get("beta_init") for r in crfn})
    text = [
        f"CRFN's modality weights β of vision and audio against {AXIS_LABEL[axis]}, "
        f"on {' and '.join(f'{s} sounds' for _, s, _ in panels if s) or dataset}",
        f"mean over each method's runs measured at a step ({_n_note(seen)})",
        "dotted: initial β " + "/".join(f"{b:g}" for b in inits if b is not None),
    ]
    if banded:
        text.append("shaded: " + _band_note(meanings, False))
    if smooth:
        text.append(_smoothing_note(smooth) + (", band edges alike" if banded else ""))
    return Figure(fig, CURVE_HEADER, rows, "; ".join(text) + ".")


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
    names = paper_labels(runs)
    labels = {g_run.id: names[g.label] for g in groups(runs) for g_run in g.runs}
    cols, nrows = len(runs), len(found)
    inches = width_inches(width)
    size = inches / cols
    rows: list[list] = []
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(
            nrows, cols, figsize=(inches, size * nrows + 0.3), squeeze=False,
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
                ax.set_title(f"{labels[run.id]}\nepisode {episode_id}, SPL {100 * e.spl:.0f} %")
                rows += [
                    [episode_id, run.id, labels[run.id], e.spl, e.success, t, *p[:2]]
                    for t, p in enumerate(e.trajectory)
                ]
    header = ["episode_id", "run", "method", "spl", "success", "t", "x", "y"]
    caption = (
        f"The same {split} episodes (rows) walked by each run (columns: "
        + ", ".join(f"{labels[r.id]} seed {r.seed}" for r in runs)
        + f"), {sounds} sounds; SPL of each episode in its title."
    )
    return Figure(fig, header, rows, caption)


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


def _best(table: dict, sounds: list[str]) -> dict[tuple[str, str], float]:
    """Per column, its best mean as printed (one decimal) where exactly one row has it: that
    cell is set in bold. A tie (two rows of 0.0, say, in a probe's table) bolds none."""
    best: dict[tuple[str, str], float] = {}
    for s in sounds:
        for metric, _ in METRICS:
            shown = [
                round(c[metric], 1)
                for row in table["rows"]
                if (c := row["cells"].get(s)) is not None and c[metric] is not None
            ]  # None: not measured (a run trained elsewhere)
            # One row: nothing to be best against. One measured (SNA of runs from elsewhere
            # is "--"): the best of the measured.
            if len(table["rows"]) > 1 and shown and shown.count(max(shown)) == 1:
                best[(s, metric)] = max(shown)
    return best


def _cell(cell: dict | None, metric: str, best: float | None) -> str:
    if cell is None or cell[metric] is None:  # None: a run of it did not measure the metric
        return "--"
    mean = f"{cell[metric]:.1f}"
    if best is not None and round(cell[metric], 1) == best:
        mean = f"\\textbf{{{mean}}}"
    one_seed = "$^\\dagger$" if cell["n"] == 1 else ""  # the interval is over episodes
    # The interval smaller than the mean: a compact column.
    return f"{mean}{{\\scriptsize$\\pm${cell[metric + '_ci95']:.1f}{one_seed}}}"


def _caption(table: dict, bold: bool) -> str:
    """Which split, checkpoint, draws, runs and interval the numbers are (plain text)."""
    cells = [c for row in table["rows"] for c in row["cells"].values()]
    if not cells:
        return f"No results: none of these runs has been evaluated so ({table['protocol']})"
    runs = sorted({c["n"] for c in cells})
    episodes = sorted({e for c in cells for e in c["episodes"]})
    draws = sorted({d for c in cells for d in c["draws"]})
    text = (
        f"Results in percent: {table['protocol']} ({'/'.join(map(str, episodes))} episodes, "
        f"{'/'.join(map(str, draws))} draws); mean over "
        f"{'/'.join(map(str, runs))} seed{'' if runs == [1] else 's'} (n) with its "
        f"{table['interval']}"
    )
    if bold:
        text += "; a column's best mean in bold (none where two rows tie)"
    if 1 in runs:
        text += "; † one seed: the interval is over episodes"
    return text


# Sets a table at its natural width, or scaled down to the column where it is wider (plain
# LaTeX with graphicx: box register 0 is a scratch box, local to the table's group).
FIT_BEGIN = "\\setbox0=\\hbox{%"
FIT_END = "}%\n\\ifdim\\wd0>\\columnwidth\\resizebox{\\columnwidth}{!}{\\box0}\\else\\box0\\fi"


def table_latex(
    table: dict, caption: str = "", label: str = "tab:results", names: dict | None = None
) -> str:
    """Table 1 layout: Heard and Unheard groups of SPL / SR / SNA (booktabs), a sound condition
    no row has left out, every text escaped, a column's unique best mean in bold, methods by
    ``names`` (the paper's short names: ``paper.paper_labels``), fitted to the column, a
    ``\\label`` to cite it by."""
    sounds = [s for s in SOUNDS if any(s in row["cells"] for row in table["rows"])]
    sounds = sounds or list(SOUNDS)  # no row at all: the empty layout
    best = _best(table, sounds)
    names = names or {}
    width = 3 * len(sounds)
    heads = " & ".join(f"\\multicolumn{{3}}{{c}}{{{s.capitalize()}}}" for s in sounds)
    rules = " ".join(f"\\cmidrule(lr){{{2 + 3 * i}-{4 + 3 * i}}}" for i in range(len(sounds)))
    lines = [
        "% requires \\usepackage{booktabs,graphicx}",
        "\\begin{table}[t]",
        "\\centering",
        "\\small",
        "\\setlength{\\tabcolsep}{3pt}",
        FIT_BEGIN,
        f"\\begin{{tabular}}{{l{'c' * width}}}",
        "\\toprule",
        f" & {heads} \\\\",
        rules,
        "Method & " + " & ".join(["SPL & SR & SNA"] * len(sounds)) + " \\\\",
        "\\midrule",
    ]
    for row in table["rows"]:
        cells = [
            _cell(row["cells"].get(s), m, best.get((s, m))) for s in sounds for m, _ in METRICS
        ]
        name = names.get(row["label"], row["label"])
        lines.append(" & ".join([latex_escape(name), *cells]) + " \\\\")
    notes = _caption(table, bool(best))
    text = f"{caption}. {notes}." if caption else f"{notes}."
    lines += [
        "\\bottomrule",
        "\\end{tabular}" + FIT_END,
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
