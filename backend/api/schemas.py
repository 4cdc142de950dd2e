"""Request and response bodies of the API (they are also its OpenAPI schema)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints

from ..aggregate import learns_betas, method_label
from ..queries import eta_seconds
from ..sweeps import MAX_RUNS

Status = Literal["queued", "running", "finished", "failed", "cancelled"]
Axis = Literal["update", "env_steps"]


def _aware(value: datetime) -> datetime:
    return value if value.tzinfo else value.replace(tzinfo=UTC)


# A timestamp as the API sends it: UTC with its offset (RFC 3339 'date-time').
Timestamp = Annotated[datetime, AfterValidator(_aware)]

# Tags are shown in every run list: a few short words, not documents (50 tags of 1 MB made each
# list response 54 MB).
MAX_TAGS = 20
Tag = Annotated[str, StringConstraints(min_length=1, max_length=64, strip_whitespace=True)]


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
    eta_seconds: float | None = None
    best_val_spl: float | None
    best_val_sr: float | None
    best_val_sna: float | None
    has_recording: bool = False
    archived_at: Timestamp | None = None
    phase: str | None = Field(
        None, description="what a running run is doing now: training, a val check, the test, ..."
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
    for name in ("created_at", "started_at", "finished_at", "heartbeat_at", "archived_at"):
        out[name] = iso_utc(out[name])
    frames = mapping["frames_per_update"] if mapping is not None else run.frames_per_update
    eta = eta_seconds(out["status"], out["fps"], out["num_updates"], out["update"], frames)
    recording = mapping["recording_path"] if mapping is not None else run.recording_path
    out.update(eta_seconds=eta, has_recording=bool(recording))
    return out


SUMMARY_COLUMNS = (
    "id", "name", "status", "preset", "sweep_id", "seed", "fusion", "dataset", "sounds", "tags",
    "notes", "created_at", "started_at", "finished_at", "heartbeat_at", "worker_id", "attempts",
    "progress", "update", "env_steps", "fps", "best_val_spl", "best_val_sr", "best_val_sna",
    "num_updates", "archived_at", "phase",
)  # fmt: skip


class RunResult(Out):
    """The run's result: its best val checkpoint on the test episodes, in %."""

    split: str
    checkpoint: int
    episodes: int
    draws: int
    spl: float
    spl_ci95: float = Field(description="95 % Student-t half-width over episodes")
    success: float
    success_ci95: float
    sna: float
    sna_ci95: float


class RunDetail(RunOut):
    config: dict[str, Any]
    error: str | None
    cancel_requested: bool
    result: RunResult | None = None
    method: str = Field(description="how results name the method (the fusion table's label)")
    learns_betas: bool = Field(description="the fusion learns beta_v, beta_a (fusion/beta_*)")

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
        )


class RunBatch(Out):
    """Several runs at once (the Compare page's one request instead of two per run)."""

    runs: list[RunDetail] = Field(description="in the order asked, without the missing ones")
    missing: list[int] = Field(description="ids with no run")
    keys: list[str] = Field(description="metric keys any of them has logged")


class RunPage(Out):
    total: int
    limit: int
    offset: int
    items: list[RunOut]


class CreateRuns(Strict):
    """A preset (optional) with config fields on top, and how many seeds (seed, seed+1, ...)."""

    preset: str | None = Field(None, description="a name from GET /api/presets")
    config: dict[str, Any] = Field(default_factory=dict, description="RunConfig fields")
    seeds: int = Field(1, ge=1, le=MAX_RUNS)
    name: str | None = Field(None, max_length=200)
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS)


class CreatedRuns(Out):
    ids: list[int]
    count: int
    sweep_id: int | None = None


class SweepIn(CreateRuns):
    grid: dict[str, list[Any]] = Field(
        default_factory=dict, description="RunConfig field -> the values to sweep over"
    )
    dry_run: bool = Field(False, description="only count (and validate) the runs")


class SweepOut(CreatedRuns):
    planned: int = Field(description="runs the grid x seeds expands to")
    dry_run: bool


class RunPatch(Strict):
    tags: list[Tag] | None = Field(None, max_length=MAX_TAGS)
    notes: str | None = Field(None, max_length=20_000)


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


class EpisodeOut(Out):
    model_config = ConfigDict(from_attributes=True)

    id: int
    run_id: int
    kind: str
    update: int
    env_steps: int
    checkpoint_update: int | None
    split: str
    sounds: str
    blank: str | None
    blank_mode: str | None = Field(None, description="probe: shuffle, mean or zero")
    draw: int = Field(0, description="evaluation draw (actions sampled with seed + draw)")
    episode_id: str
    scene_id: str
    sound: str
    success: float
    spl: float
    sna: float
    softspl: float
    num_steps: int
    num_action: int
    geodesic_distance: float
    distance_to_goal: float
    trajectory: list[list[float]]
    shortest_path: list[list[float]]


Rect = tuple[float, float, float, float]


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

    update: int = Field(description="the checkpoint's PPO update")
    episodes: int
    draws: int
    spl: float
    spl_low: float
    spl_high: float
    success: float
    success_low: float
    success_high: float
    sna: float
    sna_low: float
    sna_high: float


class ShippedStudy(Out):
    name: str
    title: str
    runs: int = Field(description="runs in its bundles")
    imported: int = Field(description="of them, already in this database")
    tag: str = Field(description="the tag its imported runs carry")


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


class HealthOut(Out):
    status: str
    database: str = Field(description="the database URL, password hidden")
    runs: dict[str, int] = Field(description="runs per status")
    token_required: bool
    workers: list[WorkerOut] = Field(description="workers with a recent heartbeat")
    local_worker: LocalWorker | None


class PresetOut(Out):
    name: str
    group: str = Field(description="the paper's experiments first")
    label: str
    config: dict[str, Any]


class FusionOut(Out):
    """A row of the fusion table (trainer/fusions.py)."""

    name: str
    label: str = Field(description="how results name the method")
    learns_betas: bool
    params: list[str] = Field(description="the config fields it takes")
    in_paper: bool = Field(description="it has the paper's presets")
