"""Seed aggregation, the results table, and figure/table export for papers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import JSONResponse, Response

from trainer import stats

from ... import aggregate, export, export_paired, paper, study
from ...models import Run
from ...store import Store
from ..deps import MetricKey, get_store, named_keys
from ..schemas import Axis, ComparisonOut, CurvesOut, FamilyOut, ResultsTableOut
from .runs import run_ids, runs_by_ids

router = APIRouter(tags=["results"])
Band = Literal["std", "ci95"]
# column (3.3 in) or page (7 in) of a two-column paper; one and two: their earlier names.
Width = Literal["column", "page", "one", "two"]
WIDTH = Query("column", description="a column (3.3 in) or the page (7 in) of a two-column paper")
Split = Literal["val", "test"]
BlankMode = Literal["shuffle", "mean", "zero"]
RUNS = run_ids()
# Metric keys or episode ids, comma-separated: no blanks, no spaces (as metrics.py's keys).
WORDS = "[^, ]+(,[^, ]+)*"
CURVE_KEYS = 6  # panels of a curves figure
MOST_DRAWN = 16  # runs a trajectory grid draws (columns)
SPLIT = Query("test", description="test: each run's best val checkpoint (the protocol)")
BLANK_MODE = Query(None, description="probe: what replaced the input (default: as stored)")
# A paired comparison's parameters: GET /api/compare and its exports take the same.
Metric = Literal["spl", "sr", "sna", "softspl"]
RUNS_A = run_ids(description="comma-separated run ids of method A")
RUNS_B = run_ids(description="comma-separated run ids of method B")
MARGIN = Query(2.0, gt=0, le=100, description="equivalence margin, in points")


@router.get("/api/aggregate/curves", response_model=CurvesOut)
def aggregate_curves(
    runs: str = RUNS,
    key: str = Query(..., max_length=100),
    axis: Axis = "update",
    band: Band = "std",
    points: int = Query(200, ge=2, le=5000, description="grid=interpolated: how many steps"),
    grid: Literal["measured", "interpolated"] = Query(
        "measured", description="measured: only steps where runs were measured (as exported)"
    ),
    store: Store = Depends(get_store),
):
    """Curves grouped by config minus seed: mean and band (``band_meaning`` says which) with
    ``n``, at the steps where the group's runs were measured (or an interpolated grid)."""
    chosen = runs_by_ids(store, runs)
    return aggregate.curves(store, chosen, key, axis, band, points, grid)


@router.get("/api/aggregate/table", response_model=ResultsTableOut)
def aggregate_table(
    runs: str = RUNS,
    split: Split = SPLIT,
    blank: Literal["audio", "visual"] | None = Query(None, description="modality probe"),
    blank_mode: BlankMode | None = BLANK_MODE,
    store: Store = Depends(get_store),
):
    """The paper's Table 1 for these runs (percentages with 95 % intervals over seeds)."""
    table = aggregate.results_table(store, runs_by_ids(store, runs), split, blank, blank_mode)
    return _public(table)


@router.get("/api/compare", response_model=ComparisonOut)
def compare(
    a: str = RUNS_A,
    b: str = RUNS_B,
    metric: Metric = "spl",
    split: Split = SPLIT,
    margin: float = MARGIN,
    blank: Literal["audio", "visual"] | None = Query(None, description="modality probe"),
    blank_mode: BlankMode | None = BLANK_MODE,
    store: Store = Depends(get_store),
):
    """A minus B, paired on shared episodes: the difference with its 95 % interval over seeds
    (Welch), p-value, equivalence within ``margin`` (TOST), probability of improvement, n, and
    the verdict as a sentence."""
    runs_a, runs_b = runs_by_ids(store, a), runs_by_ids(store, b)
    overlap = sorted({r.id for r in runs_a} & {r.id for r in runs_b})
    # Well-formed, but the runs do not go together (in both groups, other datasets, no such
    # evaluation): a 409, which no schema could have told.
    if overlap:
        raise HTTPException(409, f"runs {', '.join(map(str, overlap))} are in both a and b")
    try:
        return aggregate.compare(store, runs_a, runs_b, metric, split, margin, blank, blank_mode)
    except ValueError as exc:
        raise HTTPException(409, str(exc)) from None


# B groups of a family: each a comma-separated id list, the groups ';'-separated.
FAMILY_B = Query(
    ...,
    max_length=4000,
    pattern=r"^[1-9][0-9]{0,8}(,[1-9][0-9]{0,8})*(;[1-9][0-9]{0,8}(,[1-9][0-9]{0,8})*){0,11}$",
    description="the B groups, each comma-separated run ids, ';' between groups (at most 12)",
)


@router.get("/api/compare/family", response_model=FamilyOut)
def compare_family(
    a: str = RUNS_A,
    b: str = FAMILY_B,
    metric: Metric = "spl",
    split: Split = SPLIT,
    margin: float = MARGIN,
    store: Store = Depends(get_store),
):
    """A against each B group, the claims one family: each comparison's raw p values beside
    the Holm-adjusted ones (over the family's p, and separately over its TOST p), and the
    verdict by the adjusted ones, as ``avnav study`` draws it (backend/study.py)."""
    results = [compare(a, one, metric, split, margin, None, None, store) for one in b.split(";")]
    # A p that cannot be computed (one shared episode) counts as 1: it adjusts nothing away.
    p_holm = stats.holm([1.0 if r["p"] is None else r["p"] for r in results])
    p_eq_holm = stats.holm([r["p_equivalence"] for r in results])
    claims = []
    for r, p, p_eq in zip(results, p_holm, p_eq_holm, strict=True):
        claims.append(
            {
                "a": r["a"],
                "b": r["b"],
                "difference": r["difference"],
                "p": r["p"],
                "p_holm": p,
                "p_equivalence": r["p_equivalence"],
                "p_equivalence_holm": p_eq,
                "verdict": study.verdict(r["difference"]["mean"], p, p_eq, stats.ALPHA),
            }
        )
    return {"metric": metric, "split": split, "margin": margin, "alpha": stats.ALPHA,
            "claims": claims}  # fmt: skip


def _trajectories(store: Store, chosen: list[Run], episodes: str, split: str, sounds: str, width):
    """The trajectory grid: its rules on top of the parameters' own (ValueError: a 409)."""
    if len(chosen) > MOST_DRAWN:
        raise ValueError(f"runs: a trajectory grid draws at most {MOST_DRAWN} runs")
    if not episodes:
        raise ValueError("episodes: give the episode ids to draw, e.g. 3,17")
    return export.trajectory_grid(store, chosen, episodes.split(",")[:8], split, sounds, width)


def _public(table: dict) -> dict:
    for row in table["rows"]:
        for cell in row["cells"].values():
            cell.pop("_per_episode", None)
    return table


def _download(body: bytes, fmt: str, name: str) -> Response:
    media = {**export.FORMATS, "csv": "text/csv", "tex": "application/x-tex",
             "txt": "text/plain; charset=utf-8"}[fmt]  # fmt: skip
    headers = {"Content-Disposition": f'attachment; filename="{name}.{fmt}"'}
    return Response(body, media_type=media, headers=headers)


# Declared before the figures and tables of run lists: their paths would take "paired" as a
# name and refuse it.
# Before paired.{fmt}, which would take "caption.txt" for a format and refuse it.
@router.get(
    "/api/export/figures/paired.caption.txt",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}}},
)
def export_paired_caption(
    a: str = RUNS_A,
    b: str = RUNS_B,
    metric: Metric = "spl",
    split: Split = SPLIT,
    margin: float = MARGIN,
    width: Width = WIDTH,
    store: Store = Depends(get_store),
):
    """The forest plot's caption (plain text): what its rows, interval and band are."""
    figure = _paired_figure(a, b, metric, split, margin, width, store)
    figure.close()  # only its caption is sent
    return _download(figure.render("caption"), "txt", "paired.caption")


@router.get(
    "/api/export/figures/paired.{fmt}",
    response_class=Response,
    responses={200: {"content": {m: {} for m in (*export.FORMATS.values(), "text/csv")}}},
)
def export_paired_figure(
    fmt: Literal["pdf", "svg", "png", "csv"],
    a: str = RUNS_A,
    b: str = RUNS_B,
    metric: Metric = "spl",
    split: Split = SPLIT,
    margin: float = MARGIN,
    width: Width = WIDTH,
    store: Store = Depends(get_store),
):
    """The paired comparison's forest plot (as the Compare page draws it; ``csv``: its rows),
    for the same ``a``, ``b``, ``metric``, ``split`` and ``margin`` as ``GET /api/compare``."""
    figure = _paired_figure(a, b, metric, split, margin, width, store)
    return _download(figure.render(fmt), fmt, "paired")


def _paired_figure(a, b, metric, split, margin, width, store) -> export.Figure:
    c = compare(a, b, metric, split, margin, None, None, store)
    names = _paired_names(store, a, b)
    return export_paired.paired_figure(c, width, names)


def _paired_names(store: Store, a: str, b: str) -> tuple[str, str]:
    """A and B by the paper's short names where each side is one method (else as compared)."""
    runs_a, runs_b = runs_by_ids(store, a), runs_by_ids(store, b)
    names = paper.paper_labels([*runs_a, *runs_b])
    found = aggregate.groups([*runs_a, *runs_b])
    out = []
    for side in (runs_a, runs_b):
        ids = {r.id for r in side}
        owner = [names[g.label] for g in found if ids <= {r.id for r in g.runs}]
        out.append(owner[0] if owner else "")
    return out[0], out[1]


@router.get(
    "/api/export/tables/paired.tex",
    response_class=Response,
    responses={200: {"content": {"application/x-tex": {}}}},
)
def export_paired_table(
    a: str = RUNS_A,
    b: str = RUNS_B,
    metric: Metric = "spl",
    split: Split = SPLIT,
    margin: float = MARGIN,
    store: Store = Depends(get_store),
):
    """The paired comparison as a LaTeX table (booktabs): each same-seed pair, A - B with
    Welch, permutation, Mann-Whitney and TOST p; its caption the verdict's sentence."""
    c = compare(a, b, metric, split, margin, None, None, store)
    names = _paired_names(store, a, b)
    return _download(export_paired.paired_latex(c, names=names).encode(), "tex", "paired")


FigureName = Literal["curves", "betas", "trajectories"]


@dataclass
class FigureQuery:
    """What a figure export takes (the figure and its caption the same)."""

    runs: str = RUNS
    keys: str | None = Query(
        None, max_length=500, pattern=f"^{WORDS}$", description="curves: up to 6 keys (val/spl)"
    )
    key: list[MetricKey] = Query([], description="curves: a key, once per key (any key)")
    axis: Axis = "update"
    band: Band = "std"
    width: Width = WIDTH
    episodes: str = Query(
        "", max_length=500, pattern=f"^({WORDS})?$", description="trajectories: up to 8 ids"
    )
    split: Split = SPLIT
    sounds: Literal["heard", "unheard"] = "heard"
    smooth: float = Query(
        0.0, ge=0, le=0.99, description="curves, betas: EMA by x over the measured points"
    )
    mode: Literal["groups", "runs"] = Query(
        "groups", description="curves: seed groups (mean and band) or one curve per run"
    )
    x_min: float | None = Query(None, ge=-1e18, le=1e18, description="curves: x range shown")
    x_max: float | None = Query(None, ge=-1e18, le=1e18)
    y_min: float | None = Query(
        None, ge=-1e18, le=1e18, description="curves: y range shown (the page's units)"
    )
    y_max: float | None = Query(None, ge=-1e18, le=1e18)
    y_log: bool = Query(False, description="curves: a log y axis")


def _figure(store: Store, name: str, q: FigureQuery) -> export.Figure:
    chosen = runs_by_ids(store, q.runs)
    # What goes wrong past the parameters' own rules depends on the figure and the runs
    # (no CRFN run for betas, no episode of theirs, ...): a 409.
    try:
        if name == "curves":
            names = named_keys(q.keys, q.key, CURVE_KEYS, default=["val/spl"])
            view = export.PlotView(q.mode == "runs", (q.x_min, q.x_max), (q.y_min, q.y_max),
                                   q.y_log)  # fmt: skip
            return export.curves_figure(
                store, chosen, names, q.axis, q.band, q.width, q.smooth, view
            )
        if name == "betas":
            return export.beta_figure(store, chosen, q.axis, q.band, q.width, q.smooth)
        return _trajectories(store, chosen, q.episodes, q.split, q.sounds, q.width)
    except ValueError as exc:
        raise HTTPException(409, str(exc)) from None


# Declared before {name}.{fmt}, which would read "curves.caption" as a name and refuse it.
@router.get(
    "/api/export/figures/{name}.caption.txt",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}}},
)
def export_figure_caption(
    name: FigureName, q: FigureQuery = Depends(), store: Store = Depends(get_store)
):
    """A figure's caption (plain text): what it draws, its bands, smoothing and units, the
    notes a paper's caption says (the figure itself carries none)."""
    figure = _figure(store, name, q)
    figure.close()
    return _download(figure.render("caption"), "txt", f"{name}.caption")


@router.get(
    "/api/export/figures/{name}.{fmt}",
    response_class=Response,
    responses={200: {"content": {m: {} for m in (*export.FORMATS.values(), "text/csv")}}},
)
def export_figure(
    name: FigureName,
    fmt: Literal["pdf", "svg", "png", "csv"],
    q: FigureQuery = Depends(),
    store: Store = Depends(get_store),
):
    """A figure as PDF / SVG / PNG, or ``csv`` for the numbers it draws (each run's measured
    points and, for seed groups, the mean at each measured step with ``n``: docs/API.md); a
    Compare chart's export passes its view (smoothing, grouping, ranges, scale), so it draws
    what it shows. Its caption: ``{name}.caption.txt``."""
    figure = _figure(store, name, q)
    if fmt == "csv":
        figure.close()
    return _download(figure.render(fmt), fmt, name)


@router.get(
    "/api/export/tables/{name}.{fmt}",
    response_class=Response,
    responses={200: {"content": {"application/x-tex": {}, "text/csv": {}, "application/json": {}}}},
)
def export_table(
    name: Literal["results", "probe-audio", "probe-visual"],
    fmt: Literal["tex", "csv", "json"],
    runs: str = RUNS,
    split: Split = SPLIT,
    blank_mode: BlankMode | None = BLANK_MODE,
    store: Store = Depends(get_store),
):
    """The results table (or a modality probe's) as LaTeX booktabs, CSV or JSON."""
    blank = None if name == "results" else name.removeprefix("probe-")
    chosen = runs_by_ids(store, runs)
    table = _public(aggregate.results_table(store, chosen, split, blank, blank_mode))
    if fmt == "json":
        return JSONResponse(table)
    if fmt == "tex":
        mode = f" ({blank_mode})" if blank_mode else ""
        caption = "" if blank is None else f"Modality probe: {blank} input blanked{mode}"
        names = paper.paper_labels(chosen, ignore=("sounds",))
        tex = export.table_latex(table, caption, label=f"tab:{name}", names=names)
        return _download(tex.encode(), fmt, name)
    return _download(export.table_csv(table), fmt, name)
