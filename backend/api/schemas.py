"""Request and response bodies of the API (they are also its OpenAPI schema)."""

from __future__ import annotations

import dataclasses
from datetime import UTC, datetime
from typing import Annotated, Any, Literal, get_args

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, create_model

from trainer.presets import PRESETS
from trainer.tracking import SOURCES, STATUSES, stored_fields

from ..aggregate import METRICS as TABLE_METRICS
from ..aggregate import learns_betas, method_label
from ..inputs import MAX_NAME, MAX_NOTES, MAX_TAGS, NO_NUL, Tag
from ..queries import eta_seconds
from ..sweeps import MAX_RUNS
from .run_fields import ResumeFields, RunConfigFields, SweepGrid

Status = Literal[STATUSES]
Source = Literal[SOURCES]
Axis = Literal["update", "env_steps"]


def _aware(value: datetime) -> datetime:
    return value if value.tzinfo else value.replace(tzinfo=UTC)


# A timestamp as the API sends it: UTC with its offset (RFC 3339 'date-time').
Timestamp = Annotated[datetime, AfterValidator(_aware)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Out(BaseModel):
    """A response body: every field is always sent, so the OpenAPI schema (and the dashboard's
    TypeScript types generated from it) marks fields with defaults as required too."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class RunOut(Out):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    status: Status
    preset: str | None
    sweep_id: int | None
    seed: int
    fusion: str
    dataset: str
    sounds: str
    tags: list[str]
    notes: str
    created_at: Timestamp
    started_at: Timestamp | None
    finished_at: Timestamp | None
    heartbeat_at: Timestamp | None
    worker_id: str | None
    attempts: int
    progress: float
    update: int
    env_steps: int
    num_updates: int = 0
    fps: float | None
    eta_seconds: float | None = Field(
        None,
        description="seconds a running run has left (its training, val checks and final "
        "evaluation at the rates its trainer measured); null otherwise or before it measured",
    )
    best_val_spl: float | None
    best_val_sr: float | None
    best_val_sna: float | None
    has_recording: bool = False
    archived_at: Timestamp | None = None
    phase: str | None = Field(
        None, description="what a running run is doing now: training, a val check, the test, ..."
    )
    source: Source = Field(
        "worker",
        description="worker: trained here; client: logged by a script (import avnav); "
        "tensorboard, soundspaces: imported from a folder",
    )
    stalled_at: Timestamp | None = Field(
        None,
        description="while a running run is stalled (no new update or phase for longer than "
        "its stall limit: AVNAV_STALL_FACTOR x its update time, at least AVNAV_STALL_FLOOR_S), "
        "when it last moved; null otherwise",
    )

    @classmethod
    def of(cls, run) -> RunOut:
        return cls(**run_summary(run))


def iso_utc(value: datetime | None) -> str | None:
    """ISO 8601 with its offset: the database keeps UTC without one."""
    return None if value is None else _aware(value).isoformat()


def run_summary(run) -> dict[str, Any]:
    """A run (ORM object or row) as RunOut's JSON, without pydantic (lists of 1,000 runs)."""
    mapping = getattr(run, "_mapping", None)  # a row: by key is much faster than getattr
    if mapping is not None:
        out = {name: mapping[name] for name in SUMMARY_COLUMNS}
    else:
        out = {name: getattr(run, name) for name in SUMMARY_COLUMNS}
    for name in TIMESTAMPS:
        out[name] = iso_utc(out[name])
    recording = mapping["recording_path"] if mapping is not None else run.recording_path
    out.update(
        eta_seconds=eta_seconds(out["status"], out["eta_seconds"]), has_recording=bool(recording)
    )
    return out


# What run_summary adds to the run's own columns; every other RunOut field is a column of the
# runs table with the same name (tests/test_api.py checks both).
COMPUTED = ("has_recording",)
SUMMARY_COLUMNS = tuple(name for name in RunOut.model_fields if name not in COMPUTED)


def _is_timestamp(annotation: Any) -> bool:  # Timestamp, Timestamp | None
    return any(datetime in (a, *get_args(a)) for a in (annotation, *get_args(annotation)))


TIMESTAMPS = tuple(n for n in SUMMARY_COLUMNS if _is_timestamp(RunOut.model_fields[n].annotation))


class RunResult(Out):
    """The run's result: its best val checkpoint on the test episodes, in %."""

    split: str
    checkpoint: int | None = Field(description="the update it was scored at (null: not numbered)")
    episodes: int
    draws: int
    spl: float
    spl_ci95: float = Field(description="95 % Student-t half-width over episodes")
    success: float
    success_ci95: float
    sna: float | None = Field(description="null: not measured (a run trained elsewhere)")
    sna_ci95: float | None


class RunDetail(RunOut):
    config: dict[str, Any]
    error: str | None
    cancel_requested: bool
    result: RunResult | None = None
    method: str = Field(description="how results name the method (the fusion table's label)")
    learns_betas: bool = Field(description="the fusion learns beta_v, beta_a (fusion/beta_*)")
    machine: dict[str, Any] | None = Field(
        None,
        description="the machine its latest attempt trained on: cpu_model, cpu_flags, cores, "
        "physical_cores, memory_gb, host, python; null before it started or if trained elsewhere",
    )

    @classmethod
    def of(cls, run, result: dict | None = None) -> RunDetail:
        base = RunOut.of(run).model_dump()
        return cls(
            **base,
            config=run.config,
            error=run.error,
            cancel_requested=run.cancel_requested,
            result=result,
            method=method_label(run.config),
            learns_betas=learns_betas(run.config),
            machine=getattr(run, "machine", None),
        )


class RunLog(Out):
    """A piece of a run's log (its training processes' output), bytes ``start`` to ``end``."""

    text: str
    start: int
    end: int = Field(description="ask again with offset=end for what came after")
    exists: bool = Field(description="false: no worker has written a log for this run here")


class RunBatch(Out):
    """Several runs at once (the Compare page's one request instead of two per run)."""

    runs: list[RunDetail] = Field(description="in the order asked, without the missing ones")
    missing: list[int] = Field(description="ids with no run")
    keys: list[str] = Field(description="metric keys any of them has logged")
    labels: dict[int, str] = Field(
        description="a label per run: its seed group's (as grouped curves and tables name it), "
        "with seed and id when there are several runs"
    )


class RunListItem(RunOut):
    fields: dict[str, Any] | None = Field(
        None, description="the RunConfig fields asked for with ?fields=, by name"
    )


class RunPage(Out):
    total: int
    limit: int
    offset: int
    items: list[RunListItem]


PresetName = Literal[tuple(PRESETS)]


class CreateRuns(Strict):
    """A preset (optional) with config fields on top, and how many seeds (seed, seed+1, ...)."""

    preset: PresetName | None = Field(None, description="a name from GET /api/presets")
    config: RunConfigFields = Field(default_factory=RunConfigFields)
    seeds: int = Field(1, ge=1, le=MAX_RUNS)
    name: str | None = Field(None, max_length=MAX_NAME, pattern=NO_NUL)
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS)


class CreatedRuns(Out):
    ids: list[int]
    count: int
    sweep_id: int | None = None


class SweepIn(CreateRuns):
    grid: SweepGrid = Field(default_factory=SweepGrid)
    dry_run: bool = Field(False, description="only count (and validate) the runs")


class SweepEstimate(Out):
    """How long a sweep's runs should take, before it is queued (backend/forecast.py)."""

    timed: int = Field(description="its runs with a finished run of their length to time them")
    shortest_seconds: float | None = Field(description="the quickest timed run's duration")
    longest_seconds: float | None = Field(description="the slowest timed run's duration")
    timed_from: int = Field(
        description="runs the fewest-timed run's median is of (running ones where projected)"
    )
    projected: bool = Field(
        False, description="some runs are timed by running runs' projections (their ETA)"
    )
    work_seconds: float | None = Field(description="all its runs' durations added up")
    ahead: int = Field(description="runs queued or running before it")
    slots: int = Field(description="runs the live workers take at once")
    done_in_seconds: float | None = Field(
        description="when its last run should be done, after the runs ahead (null: unknown)"
    )


class SweepOut(CreatedRuns):
    planned: int = Field(description="runs the grid x seeds expands to")
    dry_run: bool
    estimate: SweepEstimate | None = Field(
        None, description="a dry run's: how long its runs should take, measured here"
    )


class RunPatch(Strict):
    tags: list[Tag] | None = Field(None, max_length=MAX_TAGS)
    notes: str | None = Field(None, max_length=MAX_NOTES, pattern=NO_NUL)


class Series(Out):
    key: str
    axis: Axis
    count: int = Field(description="points in range before downsampling")
    downsampled: bool
    x: list[float]
    y: list[float]
    y_min: list[float]
    y_max: list[float]


class Metrics(Out):
    run_id: int
    axis: Axis
    series: list[Series]
    last_point_id: int = Field(0, description="the newest point id when these were read")
    cursor: str = Field(
        "0.0.", description="GET .../events?after=<cursor> sends only what is newer than this"
    )


def _record_field(hint: Any, spec: dataclasses.Field) -> tuple[Any, Any]:
    default = ... if spec.default is dataclasses.MISSING else spec.default
    return hint, Field(default, description=spec.metadata.get("description") or None)


class _StoredEpisode(Out):
    model_config = ConfigDict(from_attributes=True)

    id: int
    run_id: int
    kind: str = Field(description="eval (a checkpoint's val/test episodes) or train (a sample)")
    update: int = Field(description="the update that logged it")
    env_steps: int


# A stored episode: its row's keys, then every field of trainer.tracking.EpisodeRecord (built
# from the record, so the API and the dashboard's generated types follow it).
EpisodeOut = create_model(
    "EpisodeOut",
    __base__=_StoredEpisode,
    __module__=__name__,
    **{name: _record_field(hint, spec) for name, hint, spec in stored_fields()},
)


# A list, not a tuple: schemathesis (4.32) cannot validate a response against a 3.1 tuple.
Rect = Annotated[list[float], Field(min_length=4, max_length=4)]


class FloorPlanOut(Out):
    """A scene seen from above: rectangles (x0, y0, x1, y1) in metres, drawn in this order."""

    scene_id: str
    bounds: Rect
    free: list[Rect] = Field(description="rooms and corridors (SoundSpaces: navigable cells)")
    walls: list[Rect]
    furniture: list[Rect]
    doors: list[Rect] = Field(description="the openings in the walls")
    colours: dict[str, str] = Field(description="CSS colour of each layer (and 'outside')")


class EpisodePage(Out):
    total: int
    limit: int
    offset: int
    items: list[EpisodeOut]


class CheckpointOut(Out):
    model_config = ConfigDict(from_attributes=True)

    update: int
    env_steps: int
    metrics: dict[str, float]
    created_at: Timestamp


class Evaluation(Out):
    """One checkpoint on one split, in %: means over episodes with 95 % intervals over them."""

    update: int = Field(
        description="the checkpoint's PPO update (where the episodes were logged without a"
        " checkpoint: the update they were logged at)"
    )
    checkpoint: int | None = Field(
        description="the checkpoint's update; null: episodes logged without one (a script's),"
        " never averaged with a numbered checkpoint's"
    )
    episodes: int
    draws: int
    spl: float
    spl_low: float
    spl_high: float
    success: float
    success_low: float
    success_high: float
    sna: float | None = Field(description="null: not measured (a run trained elsewhere)")
    sna_low: float | None
    sna_high: float | None


class ShippedStudy(Out):
    name: str
    title: str
    runs: int = Field(description="runs in its bundles")
    imported: int = Field(description="of them, already in this database")
    tag: str = Field(description="the tag its imported runs carry")
    run_ids: list[int] = Field(description="the ids of its runs in this database, oldest first")
    claims: str | None = Field(
        None, description="its claims between fusions (crfn:concat,...), as Compare takes them"
    )
    sounds: Literal["heard", "unheard"] | None = Field(None, description="the split they are on")


class ShippedImport(Out):
    name: str
    tag: str
    imported: int
    present: int = Field(description="runs that were already in the database (left as they are)")
    run_ids: list[int]


class Problem(Out):
    field: str
    message: str


class ErrorOut(BaseModel):
    """Every 4xx/5xx body: what is wrong, and for a 422 the problem with each field."""

    detail: str
    problems: list[Problem] | None = None


class WorkerOut(Out):
    id: str
    host: str
    max_parallel: int
    executor: str
    heartbeat_at: Timestamp | None


class WorkerExit(Out):
    code: int | None
    how: str = Field(description="how it ended: exit code or signal, in words")
    at: str
    requeued: list[int] = Field(description="its runs, queued again")


class LocalWorker(Out):
    """Under ``avnav up``: the worker it runs and restarts when it dies."""

    state: Literal["starting", "running", "restarting", "stopped"]
    pid: int | None
    restarts: int
    last_exit: WorkerExit | None


class StalledRunOut(Out):
    """A running run that has stopped moving (backend/stalls.py)."""

    id: int
    name: str
    update: int
    phase: str | None
    worker_id: str | None
    stalled_at: Timestamp = Field(description="when it last moved")
    quiet_seconds: float = Field(description="seconds since then")


class HealthOut(Out):
    status: str = Field(description='"ok", or "degraded" while the database cannot be written')
    reason: str | None = Field(
        description="why it is degraded, e.g. 'no space left on device: PATH (N bytes free)'"
    )
    database: str = Field(description="the database URL, password hidden")
    runs: dict[str, int] = Field(description="runs per status")
    token_required: bool
    workers: list[WorkerOut] = Field(description="workers with a recent heartbeat")
    local_worker: LocalWorker | None
    stalled: list[StalledRunOut] = Field(
        default_factory=list, description="running runs that have stopped moving"
    )


class RunForecastOut(Out):
    """One running or queued run in the queue's forecast."""

    id: int
    status: Literal["running", "queued"]
    expected_seconds: float | None = Field(
        description="its whole duration: the median of what the latest finished runs that did"
        " the same work here took (as many updates, envs and evaluations, the same device"
        " setting and precision; any fusion, seed or sound split); null: none has"
    )
    expected_from: int = Field(
        description="how many runs that median is of: finished ones, or running ones where"
        " expected_projected"
    )
    expected_projected: bool = Field(
        False,
        description="no finished run did its work: expected_seconds is the median of what"
        " expected_from running runs of its work project (seconds trained plus their ETA)",
    )
    starts_in_seconds: float | None = Field(
        description="0 for a running run; null while no worker is alive or the slot it waits"
        " for is held by a run of unknown length"
    )
    done_in_seconds: float | None = Field(
        description="when it should be done: a running run's own ETA, a queued run's start plus"
        " its expected duration (for the updates it has left); null: unknown"
    )


class QueueOut(Out):
    """When the running and queued runs will be done (backend/forecast.py)."""

    slots: int = Field(description="runs the workers alive now take at once")
    runs: list[RunForecastOut] = Field(
        description="the runs on a live worker, then the waiting ones in the order workers take"
        " them (a dead worker's run waits again)"
    )
    done_in_seconds: float | None = Field(description="until the last is done; null: unknown")
    work_seconds: float | None = Field(description="their running time added up; null: unknown")


class PresetOut(Out):
    name: str
    group: str = Field(description="the paper's experiments first")
    label: str
    config: dict[str, Any]


class MetricOut(Out):
    key: str
    description: str


class MetricCatalog(Out):
    """The metric keys runs log (trainer/tracking.py METRICS)."""

    metrics: list[MetricOut]
    run_panels: list[str] = Field(description="the run page's panels until a user changes them")
    compare_keys: list[str] = Field(description="the compare page's curve: the first one logged")


class FusionOut(Out):
    """A row of the fusion table (trainer/fusions.py)."""

    name: str
    label: str = Field(description="how results name the method")
    learns_betas: bool
    params: list[str] = Field(description="the config fields it takes")
    in_paper: bool = Field(description="it has the paper's presets")


# ---- results: grouped curves, the results table, a paired comparison -------------------------


class CurveGroupOut(Out):
    label: str
    runs: list[int]
    x: list[float]
    mean: list[float | None] = Field(description="null where no run has a value")
    lower: list[float | None]
    upper: list[float | None]
    n: list[int] = Field(description="runs with a value at each step")


class CurvesOut(Out):
    key: str
    axis: Axis
    band: Literal["std", "ci95"]
    band_meaning: str
    grid: Literal["measured", "interpolated"] = Field(
        description="measured: only steps where a run was measured (each mean over the runs "
        "measured there); interpolated: `points` even steps, runs interpolated"
    )
    groups: list[CurveGroupOut]


def _metric_fields(metrics: tuple[str, ...]) -> dict[str, Any]:
    """Each metric's mean and interval half-width, and its IQM with a bootstrap interval."""
    fields: dict[str, Any] = {}
    for m in metrics:
        # null: a run of the cell was trained elsewhere and did not measure it (SNA, say)
        fields[m] = (float | None, Field(description="mean over the cell's runs, in %"))
        fields[f"{m}_ci95"] = (float | None, Field(description="95 % Student-t half-width"))
        for suffix in ("iqm", "iqm_low", "iqm_high"):
            fields[f"{m}_{suffix}"] = (float | None, Field(None, description="several runs only"))
    return fields


class _CellBase(Out):
    n: int = Field(description="runs (training seeds) in the cell")
    runs: list[int]
    episodes: list[int] = Field(description="episodes per run (distinct values)")
    draws: list[int] = Field(description="evaluation draws per run (distinct values)")
    checkpoints: list[int | None] = Field(
        description="the update each run was scored at (null: the run numbered none)"
    )
    over: Literal["seeds", "episodes"] = Field(description="episodes: one run, say so")
    note: str | None


TableCellOut = create_model(
    "TableCellOut", __base__=_CellBase, __module__=__name__, **_metric_fields(TABLE_METRICS)
)


class TableRowOut(Out):
    label: str
    runs: list[int]
    cells: dict[Literal["heard", "unheard"], TableCellOut]


class ResultsTableOut(Out):
    split: str
    blank: str | None
    blank_mode: str | None
    columns: list[str]
    interval: str
    protocol: str = Field(description="which episodes of which checkpoint, averaged how")
    rows: list[TableRowOut]


class IntervalOut(Out):
    mean: float
    low: float
    high: float
    half: float
    n: int
    over: str


class GroupOut(Out):
    label: str
    runs: list[int]


class PairOut(Out):
    seed: int
    difference: IntervalOut
    p: float | None = Field(description="null: one shared episode, no test")


class SensitivityOut(Out):
    """What a Welch test over these seeds can find: its smallest difference at this power."""

    seed_sd: float | None = Field(description="the runs' SD pooled over A and B, in points")
    detectable: float | None = Field(
        description="the smallest true difference found with this power if both groups spread "
        "by seed_sd (points); null with fewer than 2 runs a side or no spread"
    )
    power: float
    alpha: float


class PermutationOut(Out):
    p: float
    exact: bool = Field(description="every relabelling of the seeds counted (else Monte Carlo)")
    relabellings: int
    error: float = Field(description="p's standard error (0 when exact)")


class ComparisonOut(Out):
    """Method A minus method B, paired on the episodes all their runs share (points)."""

    metric: str
    split: str
    blank: str | None
    margin: float
    n_a: int
    n_b: int
    episodes: int = Field(description="shared episodes per run")
    difference: IntervalOut
    p: float | None = Field(description="Welch's over seeds (one run a side: a paired t over "
                            "episodes); null: one shared episode, no test")  # fmt: skip
    p_permutation: float | None = Field(
        None, description="the permutation test's over seeds (null with one run a side)"
    )
    permutation: PermutationOut | None = None
    p_mann_whitney: float | None = Field(None, description="Mann-Whitney U's over seeds")
    p_equivalence: float = Field(description="TOST within the margin")
    significant: bool
    equivalent: bool
    verdict: str
    scope: str = Field(description="methods (over seeds) or these checkpoints (one run a side)")
    sentence: str
    a: GroupOut
    b: GroupOut
    a_runs: list[float] = Field(description="each run's score of A, in points")
    b_runs: list[float]
    pairs: list[PairOut] = Field(description="same-seed pairs, over episodes")
    draws: list[int]
    checkpoints: dict[str, int | None] = Field(
        description="run id -> the update it was scored at (null: the run numbered none)"
    )
    probability_of_improvement: IntervalOut
    sensitivity: SensitivityOut


# ---- the sweep view (backend/sweep_view.py) --------------------------------------------------


class SweepSummaryOut(Out):
    id: int
    name: str
    preset: str | None
    created_at: Timestamp
    fields: list[str] = Field(description="the grid's fields, less seed")
    seeds: int
    runs: int
    finished: int


class SweepPresetOut(Out):
    """A named sweep: a preset, a grid over its fields and seeds (trainer/presets.py)."""

    name: str
    label: str
    preset: str
    grid: dict[str, list[Any]]
    seeds: int


class SweepPointOut(Out):
    run: int
    seed: int
    metric: float = Field(description="the run's score, in %")


class SweepValueOut(Out):
    """The runs that had one value of a field: their points, mean and 95 % Student-t interval
    over them (null with no scored run; low = high = mean with one)."""

    value: Any = None
    points: list[SweepPointOut]
    n: int
    mean: float | None
    low: float | None
    high: float | None
    half: float | None


class SweepFieldOut(Out):
    field: str
    values: list[SweepValueOut] = Field(description="in axis order: numbers ascending")


class SweepRunOut(Out):
    id: int
    name: str
    status: Status
    seed: int
    values: dict[str, Any] = Field(description="the swept fields' values")
    metric: float | None = Field(description="its score in %; null: none yet")


class SweepViewOut(Out):
    id: int
    name: str
    preset: str | None
    created_at: Timestamp
    grid: dict[str, list[Any]]
    seeds: int
    fields: list[str] = Field(description="the swept fields: the grid's, less seed")
    metric: str
    metric_label: str
    unit: str
    interval: str
    runs: list[SweepRunOut] = Field(description="best first; runs without a score last")
    scored: int = Field(description="runs with a score")
    per_field: list[SweepFieldOut]
    overall: SweepValueOut = Field(description="every scored run together")


class FamilyClaimOut(Out):
    """One claim of a family: A minus this B, its raw and its Holm-adjusted p values."""

    a: GroupOut
    b: GroupOut
    difference: IntervalOut
    p: float | None = Field(description="Welch's, unadjusted (null: no test, counted as 1)")
    p_holm: float = Field(description="Holm-adjusted over the family's claims")
    p_equivalence: float = Field(description="TOST within the margin, unadjusted")
    p_equivalence_holm: float = Field(description="TOST, Holm-adjusted over the family")
    verdict: Literal["better", "worse", "equivalent", "inconclusive"] = Field(
        description="by the adjusted p values, docs/STUDY.md's rule"
    )


class FamilyOut(Out):
    """A against several B groups as one family of claims (``avnav study``'s Holm)."""

    metric: str
    split: str
    margin: float
    alpha: float
    claims: list[FamilyClaimOut] = Field(description="in the order of the B groups asked")


class ResumeRun(Strict):
    """A resume's changes to the run's config (none: it goes on as it was)."""

    config: ResumeFields = Field(default_factory=ResumeFields)


class NoticeOut(Out):
    """An event of a run or a sweep (finished, failed, stalled), as every channel tells it."""

    id: int = Field(description="its cursor: GET /api/notifications?after=ID")
    subject: Literal["run", "sweep"]
    subject_id: int
    event: Literal["finished", "failed", "stalled"]
    run_id: int | None
    sweep_id: int | None
    name: str
    text: str = Field(description="one line: what happened, with the best val SPL")
    best_val_spl: float | None
    path: str = Field(description="the dashboard's page of it, e.g. /#/run/12")
    at: str = Field(description="when it happened (UTC)")
    delivery: Literal["off", "pending", "delivered", "undelivered"] = Field(
        description="how far its delivery to AVNAV_NOTIFY got (off: none configured)"
    )
