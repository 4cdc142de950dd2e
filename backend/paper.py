"""How the exported figures and tables look and name things, in one place so that every export
agrees: the paper's sizes (a column, a page), one font family for text and math, k/M ticks,
SPL/SR/SNA in percent as in the tables, and the methods by the paper's short names."""

from __future__ import annotations

import math

from trainer.fusions import FUSIONS

from .aggregate import groups, method_label
from .models import Run

# Inches: one column and the whole page of a two-column paper (its text width). "one" and
# "two" are the names an earlier export took; they still work.
WIDTHS = {"column": 3.3, "page": 7.0}
WIDTH_NAMES = {"one": "column", "two": "page"}
STYLE = {
    # One family for text and math: DejaVu Serif (shipped with matplotlib, so the same glyphs
    # and the same bytes on every machine) and mathtext's DejaVu Serif set for the betas.
    "font.family": "serif",
    "font.serif": ["DejaVu Serif"],
    "mathtext.fontset": "dejavuserif",
    "font.size": 7,
    "axes.titlesize": 7,
    "axes.labelsize": 7,
    "legend.fontsize": 6.5,
    "xtick.labelsize": 6.5,
    "ytick.labelsize": 6.5,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "legend.handlelength": 1.6,
    "legend.columnspacing": 1.0,
    "pdf.fonttype": 42,  # embed TrueType: text stays text in the PDF
    "svg.fonttype": "none",
    "svg.hashsalt": "avnav",  # fixed ids in the SVG, with UNDATED: the same figure, the same bytes
    # No tight bounding box: the file is exactly the width asked for, so that a column figure
    # is set at its natural size (layout="constrained" keeps labels and legend inside).
}
# Metric names shown in percent, as the results tables show them (their values are fractions).
PERCENT = {"spl", "sr", "success", "sna", "softspl"}


def width_name(width: str) -> str:
    """'column' or 'page' (the older 'one' and 'two' too)."""
    name = WIDTH_NAMES.get(width, width)
    if name not in WIDTHS:
        raise ValueError(f"width: {width!r} is not one of {', '.join(WIDTHS)}")
    return name


def width_inches(width: str) -> float:
    return WIDTHS[width_name(width)]


def si_tick(value: float, _pos=None) -> str:
    """Ticks in k and M frames: 50000 -> '50k', 1500000 -> '1.5M', 40 -> '40'."""
    size = abs(value)
    if size >= 1e6:
        return f"{value / 1e6:g}M"
    if size >= 1e3:
        return f"{value / 1e3:g}k"
    return f"{value:g}"


def in_percent(key: str, values) -> bool:
    """Whether a series is drawn in percent: an SPL, SR, SNA logged as a fraction."""
    if key.rpartition("/")[2] not in PERCENT:
        return False
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return bool(finite) and min(finite) >= 0 and max(finite) <= 1


def method_name(config: dict) -> str:
    """The paper's short name of a run's method (AV-Nav, CRFN, w/o FC); a one-sense agent or a
    config from elsewhere as results name it."""
    spec = FUSIONS.get(config.get("fusion", "concat"))
    both = config.get("audio", True) and config.get("visual") != "none"
    if spec is None or not both or "num_updates" not in config and "fusion" not in config:
        return method_label(config)
    return spec.paper_method_label(config)


def paper_labels(runs: list[Run], ignore: tuple[str, ...] = ()) -> dict[str, str]:
    """For each group of ``runs`` (as ``aggregate.groups(runs, ignore)`` labels it), the name a
    figure or table gives it: the paper's short name, or the group's full label where two
    groups would share the short one (two CRFN of different beta_init, say)."""
    found = groups(runs, ignore)
    short = {g.label: method_name(g.runs[0].config) for g in found}
    names = list(short.values())
    return {label: name if names.count(name) == 1 else label for label, name in short.items()}


def sounds_of(runs: list[Run]) -> list[str | None]:
    """The sound conditions of ``runs`` (unheard first: the paper's main task); None for runs
    whose config has none (trained elsewhere)."""
    found = {r.config.get("sounds") for r in runs}
    return sorted(found, key=lambda s: (s is None, s != "unheard", str(s)))
