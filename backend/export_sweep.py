"""The sweep page's figure for a paper: per swept field, the metric against the field's values
(one point per seed, the mean with its 95 % Student-t interval); with two fields or more, a
parallel-coordinates panel of every run too. Drawn from ``GET /api/sweeps/{id}``'s answer, so
the figure, its CSV and the page say the same numbers."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from .export import STYLE, Figure
from .paper import width_inches

HEADER = ["row", "field", "value", "run", "seed", "metric", "mean", "low", "high", "n"]
# A fraction's interval past [0, 100] % holds no run (2 seeds: t = 12.7): drawn cut there, the
# CSV keeps scipy's numbers.
RANGE = (0.0, 100.0)


def value_text(value) -> str:
    return "null" if value is None else str(value)


def _rows(view: dict) -> list[list]:
    rows: list[list] = []
    for f in view["per_field"]:
        for v in f["values"]:
            value = value_text(v["value"])
            rows += [["point", f["field"], value, p["run"], p["seed"], p["metric"], "", "", "", ""]
                     for p in v["points"]]  # fmt: skip
            rows.append(["mean", f["field"], value, "", "", "", v["mean"], v["low"], v["high"],
                         v["n"]])  # fmt: skip
    return rows


def _field_panel(ax, field: dict, label: str) -> None:
    values = field["values"]
    seeds = sorted({p["seed"] for v in values for p in v["points"]})
    offset = {s: (i - (len(seeds) - 1) / 2) * 0.08 for i, s in enumerate(seeds)}
    for x, v in enumerate(values):
        xs = [x - 0.18 + offset[p["seed"]] for p in v["points"]]
        ax.plot(xs, [p["metric"] for p in v["points"]], "o", ms=2.5, color="0.55", lw=0)
        if v["mean"] is None:
            continue
        if v["n"] > 1:
            low, high = max(RANGE[0], v["low"]), min(RANGE[1], v["high"])
            ax.plot([x + 0.1, x + 0.1], [low, high], color="k", lw=1.0)
        ax.plot([x + 0.1], [v["mean"]], marker="D", ms=3.5, color="k")
    ax.set_xticks(range(len(values)), [value_text(v["value"]) for v in values])
    ax.set_xlim(-0.6, len(values) - 0.4)
    ax.set_xlabel(field["field"])
    ax.set_ylabel(f"{label} (%)")


def _parallel_panel(ax, view: dict) -> None:
    """Each run a line over one axis per field and the metric (last), coloured by the metric."""
    fields = view["fields"]
    scored = [r for r in view["runs"] if r["metric"] is not None]
    order = {f["field"]: [value_text(v["value"]) for v in f["values"]] for f in view["per_field"]}
    top = max(len(v) for v in order.values()) - 1 or 1
    lo = min((r["metric"] for r in scored), default=0.0)
    hi = max((r["metric"] for r in scored), default=1.0)
    span = hi - lo or 1.0
    cmap = plt.get_cmap("viridis")
    # A run whose value is not on the field's axis (none that the grid expanded) is left out.
    scored = [r for r in scored if all(value_text(r["values"][f]) in order[f] for f in fields)]
    for r in scored:
        ys = [order[f].index(value_text(r["values"][f])) / max(len(order[f]) - 1, 1) * top
              for f in fields]  # fmt: skip
        ys.append((r["metric"] - lo) / span * top)
        ax.plot(range(len(ys)), ys, color=cmap((r["metric"] - lo) / span), lw=0.9, alpha=0.9)
    for i, f in enumerate(fields):
        ax.axvline(i, color="0.3", lw=0.6)
        n = len(order[f])
        for j, text in enumerate(order[f]):
            ax.text(i - 0.04, j / max(n - 1, 1) * top, text, ha="right", va="center", fontsize=6)
    ax.axvline(len(fields), color="0.3", lw=0.6)
    for y in np.linspace(0, top, 3):
        ax.text(len(fields) + 0.04, y, f"{lo + y / top * span:.1f}", va="center", fontsize=6)
    ax.set_xticks(range(len(fields) + 1), [*fields, "metric (%)"])
    ax.set_yticks([])
    ax.set_xlim(-0.5, len(fields) + 0.5)
    for side in ("left", "bottom"):
        ax.spines[side].set_visible(False)
    ax.tick_params(axis="x", length=0)


def sweep_figure(view: dict, width: str = "page") -> Figure:
    """One panel per swept field; with two or more, the parallel coordinates beside them."""
    panels = len(view["per_field"]) + (len(view["fields"]) >= 2)
    if panels == 0:
        raise ValueError("the sweep has no swept field (only seeds): nothing to draw against")
    if view["scored"] == 0:
        raise ValueError(f"no run of sweep {view['id']} has a {view['metric_label']} yet")
    label = view["metric_label"].split(" (")[0]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(
            1, panels, figsize=(width_inches(width), 2.2), squeeze=False, layout="constrained"
        )
        for ax, field in zip(axes[0], view["per_field"], strict=False):
            _field_panel(ax, field, label)
        if len(view["fields"]) >= 2:
            _parallel_panel(axes[0][-1], view)
        fig.suptitle(
            f"{view['name']}: {view['metric_label']}; grey: one run each; black: mean with its "
            f"{view['interval'].split(' (')[0]} (cut at 0-100 %)",
            fontsize=6,
        )
    return Figure(fig, HEADER, _rows(view))
