"""Seed aggregation, the results table, and figure/table export for papers."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import JSONResponse, Response

from trainer import stats

from ... import aggregate, export, export_paired, study
from ...models import Run
from ...store import Store
from ..deps import get_store
from ..schemas import Axis, ComparisonOut, CurvesOut, FamilyOut, ResultsTableOut
from .runs import run_ids, runs_by_ids

router = APIRouter(tags=["results"])
Band = Literal["std", "ci95"]
Width = Literal["one", "two"]
Split = Literal["val", "test"]
BlankMode = Literal["shuffle", "mean", "zero"]
RUNS = run_ids()
# Metric keys or episode ids, comma-separated: no blanks, no spaces (as metrics.py's keys).
WORDS = "[^, ]+(,[^, ]+)*"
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
    points: int = Query(200, ge=2, le=5000),
    at: Literal["grid", "measured"] = Query(
        "grid",
        description="grid: interpolated on ``points`` steps; measured: only at the steps the "
        "group's runs measured, each over the runs measured there (``n``)",
    ),
    store: Store = Depends(get_store),
):
    """Curves grouped by config minus seed: mean and band (``band_meaning`` says which)."""
    chosen = runs_by_ids(store, runs)
    return aggregate.curves(store, chosen, key, axis, band, points, at == "measured")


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
    media = {**export.FORMATS, "csv": "text/csv", "tex": "application/x-tex"}[fmt]
    headers = {"Content-Disposition": f'attachment; filename="{name}.{fmt}"'}
    return Response(body, media_type=media, headers=headers)


# Declared before the figures and tables of run lists: their paths would take "paired" as a
# name and refuse it.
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
    width: Width = "one",
    store: Store = Depends(get_store),
):
    """The paired comparison's forest plot (as the Compare page draws it; ``csv``: its rows),
    for the same ``a``, ``b``, ``metric``, ``split`` and ``margin`` as ``GET /api/compare``."""
    c = compare(a, b, metric, split, margin, None, None, store)
    return _download(export_paired.paired_figure(c, width).render(fmt), fmt, "paired")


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
    return _download(export_paired.paired_latex(c).encode(), "tex", "paired")


@router.get(
    "/api/export/figures/{name}.{fmt}",
    response_class=Response,
    responses={200: {"content": {m: {} for m in (*export.FORMATS.values(), "text/csv")}}},
)
def export_figure(
    name: Literal["curves", "betas", "trajectories"],
    fmt: Literal["pdf", "svg", "png", "csv"],
    runs: str = RUNS,
    keys: str = Query(
        "val/spl", max_length=500, pattern=f"^{WORDS}$", description="curves: up to 6 keys"
    ),
    axis: Axis = "update",
    band: Band = "std",
    width: Width = "two",
    episodes: str = Query(
        "", max_length=500, pattern=f"^({WORDS})?$", description="trajectories: up to 8 ids"
    ),
    split: Split = SPLIT,
    sounds: Literal["heard", "unheard"] = "heard",
    smooth: float = Query(0.0, ge=0, le=0.99, description="curves, betas: EMA as on Compare"),
    mode: Literal["groups", "runs"] = Query(
        "groups", description="curves: seed groups (mean and band) or one curve per run"
    ),
    x_min: float | None = Query(None, ge=-1e18, le=1e18, description="curves: x range shown"),
    x_max: float | None = Query(None, ge=-1e18, le=1e18),
    y_min: float | None = Query(None, ge=-1e18, le=1e18, description="curves: y range shown"),
    y_max: float | None = Query(None, ge=-1e18, le=1e18),
    y_log: bool = Query(False, description="curves: a log y axis"),
    store: Store = Depends(get_store),
):
    """A figure as PDF / SVG / PNG, or ``csv`` for the numbers it draws; a Compare chart's
    export passes its view (smoothing, grouping, ranges, scale), so it draws what it shows."""
    chosen = runs_by_ids(store, runs)
    # What goes wrong past the parameters' own rules depends on the figure and the runs
    # (no CRFN run for betas, no episode of theirs, ...): a 409.
    try:
        if name == "curves":
            names = keys.split(",")[:6]
            view = export.PlotView(mode == "runs", (x_min, x_max), (y_min, y_max), y_log)
            figure = export.curves_figure(store, chosen, names, axis, band, width, smooth, view)
        elif name == "betas":
            figure = export.beta_figure(store, chosen, axis, band, width, smooth)
        else:
            figure = _trajectories(store, chosen, episodes, split, sounds, width)
    except ValueError as exc:
        raise HTTPException(409, str(exc)) from None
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
        tex = export.table_latex(table, caption, label=f"tab:{name}")
        return _download(tex.encode(), fmt, name)
    return _download(export.table_csv(table), fmt, name)
