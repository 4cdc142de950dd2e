"""Result bundles: what a run's result needs, without its weights, to commit and load anywhere.

A bundle folder holds ``manifest.json`` and one folder per run, named by the run's bundle id:

* ``run.json``: the run row (config, status, seed, tags, notes, times, best val metrics);
* ``points.csv.gz``: every metric point (update, env_steps, key, value, wall_time);
* ``episodes.jsonl.gz``: the evaluation records of the test split (every draw, the modality
  probe), with trajectories and shortest paths for the first draw's unblanked episodes only
  (the others keep their metrics: a trajectory is most of a record's size and the figures
  draw those of draw 0); ``--all-episodes`` adds the val checks' and training's records;
* ``checkpoints.json``: the checkpoint rows' updates and metrics (no weights, no paths).

Floats are written with ``repr`` (JSON and CSV), so an import stores exactly the numbers
that were exported. A run's bundle id is derived from what identifies it (name, creation time,
config), stored with the exported run and with the run an import creates, so importing a
bundle twice, or into the database it came from, adds nothing.

A bundle is untrusted input: anyone may have written it. An import checks each run as an API
create checks its body (a result's status only, the config and its data folder, the limits on
names, tags and notes), every row for its types and finite numbers, opens only regular files
inside the bundle (plain names, no links), reads them streaming within the limits below, and
writes all of a bundle's runs in one transaction or none. A refusal is a BundleError of one
line that names the file, and the field.
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import io
import itertools
import json
import math
import re
from array import array
from collections.abc import Iterator
from dataclasses import MISSING, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    GetPydanticSchema,
    StringConstraints,
    TypeAdapter,
    ValidationError,
    create_model,
)
from pydantic_core import core_schema
from sqlalchemy import DateTime, select, text
from sqlalchemy.orm import Session

from trainer.config import ConfigError, RunConfig, problems
from trainer.tracking import SOURCES, stored_fields

from . import ingest, rollups
from .bundle_files import BundleError, Folder, csv_rows, json_bytes, lines
from .inputs import MAX_NAME, MAX_NOTES, MAX_TAGS, Tag, check_data_folder
from .models import Checkpoint, Episode, MetricPoint, Run
from .store import _EPISODE_COLUMNS, _EPISODE_JSON, _POINT_COLUMNS, Store, _copy_rows

FORMAT = "avnav-bundle"
VERSION = 1
# Columns of a run that say where and how it ran on this machine, not what it found: a bundle
# leaves them out (an imported run gets its own bundle id and no folder). Every other column of
# the runs table travels, and BundleRun below says what an import accepts in it.
LOCAL = (
    "id", "sweep_id", "heartbeat_at", "worker_id", "cancel_requested", "run_dir",
    "recording_path", "archived_at", "bundle_id", "phase", "eta_seconds", "trained_seconds",
    "external_id",  # a client's key finds its live run; a copy elsewhere is not that run
    "stalled_at",  # the state of a live attempt (backend/stalls.py)
)  # fmt: skip
RUN_FIELDS = tuple(c.name for c in Run.__table__.columns if c.name not in LOCAL)
DATES = tuple(n for n in RUN_FIELDS if isinstance(Run.__table__.c[n].type, DateTime))
EPISODE_SKIP = ("id", "run_id")
HEAVY = ("trajectory", "shortest_path")
POINT_HEADER = ("update", "env_steps", "key", "value", "wall_time")

RESULT_STATUSES = ("finished", "failed", "cancelled")  # a bundle is a result: nothing to train
BUNDLE_ID = re.compile(r"[A-Za-z0-9_-]{1,32}")  # a folder's name, never a path (the column: 32)
# A study's claims, "A:B" between fusions, as the Compare page takes them (at most 12).
_FUSION = r"[a-z0-9][a-z0-9_-]{0,39}"
CLAIMS = re.compile(rf"{_FUSION}:{_FUSION}(,{_FUSION}:{_FUSION}){{0,11}}")
INT4 = 2**31 - 1  # the largest value Postgres' integer columns hold
MAX_POSES = 10_001  # a trajectory's: RunConfig allows episodes of at most 10,000 actions
MAX_KEY = 100  # a metric key's length (metric_points.key)
CONFIG_COPIES = ("seed", "fusion", "dataset", "sounds")  # run columns copied from its config
POINT_CHUNK = 100_000  # points written (and rolled up) at a time by an import
_PG_IMPORT_LOCK = 0x415642  # "AVB": one import writes at a time (SQLite's writes are serial)


@dataclass
class ImportReport:
    imported: dict[str, int] = field(default_factory=dict)  # bundle id -> new run id
    present: dict[str, int] = field(default_factory=dict)  # bundle id -> run id already there


# ---- what an import accepts: every column a bundle carries, typed, finite, within the API's
# limits (a value a column or a response cannot hold would fail later, as a 500) -------------


def _utc(value: datetime) -> datetime:
    """The database keeps UTC without an offset: a time with one is converted."""
    return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo else value


Count = Annotated[int, Field(ge=0, le=INT4)]
Int4 = Annotated[int, Field(ge=-INT4 - 1, le=INT4)]
Time = Annotated[datetime, AfterValidator(_utc)]
Key = Annotated[str, StringConstraints(min_length=1, max_length=MAX_KEY)]
# Floats are finite everywhere (allow_inf_nan): JSON responses cannot send NaN or infinity.
_STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)


Short = Annotated[str, StringConstraints(max_length=100)]


class BundleMachine(BaseModel):
    """The machine a run trained on (trainer.system_metrics.machine_record): a study's numbers
    (frames/s, hours) mean something only with the CPU that gave them. Every field may be
    missing or null (a record written before it existed, or a machine that did not say)."""

    model_config = _STRICT

    cpu_model: Short | None = None
    cpu_family: Short | None = None
    cpu_model_number: Short | None = None
    # /proc/cpuinfo's flags: lower-case words; ~170 on the CPUs seen, room for more.
    cpu_flags: list[Annotated[str, StringConstraints(pattern=r"^[a-z0-9_.]{1,40}$")]] = Field(
        default_factory=list, max_length=1000
    )
    cores: Count | None = None
    physical_cores: Count | None = None
    memory_gb: Annotated[float, Field(ge=0.0)] | None = None
    host: Annotated[str, StringConstraints(max_length=255)] | None = None
    python: Short | None = None


class BundleRun(BaseModel):
    """run.json. A field a bundle lacks (written before the column existed) takes the column's
    default; tests/test_bundle_attacks.py checks that every column a bundle carries is here."""

    model_config = _STRICT

    bundle_id: str
    name: Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME)]
    status: Literal[RESULT_STATUSES]
    source: Literal[SOURCES] = "worker"
    preset: Annotated[str, StringConstraints(max_length=100)] | None = None
    config: dict[str, Any]  # RunConfig's fields, checked by _check_config
    seed: int
    fusion: str
    dataset: Annotated[str, StringConstraints(max_length=300)]  # its column's (a config's: any)
    sounds: str
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS)
    notes: Annotated[str, StringConstraints(max_length=MAX_NOTES)] = ""
    created_at: Time
    started_at: Time | None = None
    finished_at: Time | None = None
    attempts: Count = 0
    progress: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    update: Count = 0
    env_steps: Count = 0
    fps: Annotated[float, Field(ge=0.0)] | None = None
    error: str | None = None
    best_val_spl: float | None = None
    best_val_sr: float | None = None
    best_val_sna: float | None = None
    num_updates: Count = 0
    frames_per_update: Count = 0
    machine: BundleMachine | None = None


class BundleCheckpoint(BaseModel):
    model_config = _STRICT

    update: Count
    env_steps: Count
    metrics: dict[Key, float]


_CHECKPOINTS = TypeAdapter(list[BundleCheckpoint])
_IMPORT_TAGS = TypeAdapter(list[Tag])

# A position's coordinate (metres, and degrees for a pose's rotation), kept int or float as
# written so that an import stores what was exported; refused as one error, not one per type.
Coordinate = Annotated[
    int | float,
    GetPydanticSchema(
        lambda _type, _handler: core_schema.union_schema(
            [
                core_schema.int_schema(ge=-(10**6), le=10**6, strict=True),
                core_schema.float_schema(ge=-1e6, le=1e6, allow_inf_nan=False, strict=True),
            ],
            custom_error_type="coordinate",
            custom_error_message="not a number within ±1,000,000",
        )
    ),
]
_PATHS = {
    "trajectory": Annotated[  # poses [x, y, rotation], one per step
        list[Annotated[list[Coordinate], Field(min_length=3, max_length=3)]],
        Field(max_length=MAX_POSES),
    ],
    "shortest_path": Annotated[  # positions [x, y]
        list[Annotated[list[Coordinate], Field(min_length=2, max_length=2)]],
        Field(max_length=MAX_POSES),
    ],
}


def _record_type(name: str, hint: Any, spec) -> Any:
    """What an import accepts in one EpisodeRecord field: its type from the annotation (an
    optional one may be null), a text field's length from its declaration."""
    optional = type(None) in get_args(hint)
    inner = next(a for a in get_args(hint) if a is not type(None)) if optional else hint
    base = get_origin(inner) or inner
    if base is str:
        checked = Annotated[str, StringConstraints(max_length=spec.metadata["max_length"])]
    elif base is list:
        checked = _PATHS[name]  # a new list field needs its shape here
    else:
        checked = {int: Int4, float: float}[base]
    return checked | None if optional else checked


def _episode_model() -> type[BaseModel]:
    """An episode line: the row's own columns and every stored EpisodeRecord field, derived
    from the record so that they cannot drift apart."""
    fields: dict[str, Any] = {
        "kind": (Literal["eval", "train"], ...),
        "update": (Count, ...),
        "env_steps": (Count, ...),
    }
    for name, hint, spec in stored_fields():
        default = ... if spec.default is MISSING else spec.default
        fields[name] = (_record_type(name, hint, spec), default)
    return create_model("BundleEpisode", __config__=_STRICT, **fields)


_EPISODE = _episode_model()
# An episode row as an import holds it: its values in this order (list fields as JSON text),
# the run's id put first once the run is written.
EPISODE_ROW = tuple(c for c in _EPISODE_COLUMNS if c != "run_id")
_EPISODE_PLAN = tuple((c, c in _EPISODE_JSON) for c in EPISODE_ROW)


def bundle_id_of(run: Run) -> str:
    """The run's bundle id: kept from an import, else derived from name, creation time and
    config (stable across exports of the same run)."""
    if run.bundle_id:
        return run.bundle_id
    identity = json.dumps(
        [run.name, run.created_at.isoformat(), run.config], sort_keys=True, default=str
    )
    return hashlib.sha256(identity.encode()).hexdigest()[:16]


def _episode_row(episode: Episode, keep_heavy: bool) -> dict:
    row = {
        c.name: getattr(episode, c.name)
        for c in Episode.__table__.columns
        if c.name not in EPISODE_SKIP
    }
    if not keep_heavy:
        row.update({k: [] for k in HEAVY})
    return row


def export_runs(
    store: Store,
    run_ids: list[int],
    out: Path,
    all_episodes: bool = False,
    title: str | None = None,
    claims: str | None = None,
    sounds: str | None = None,
) -> list:
    """Write one bundle folder per run under ``out`` (and the manifest, with ``title``, the
    study's ``claims`` ("crfn:concat,crfn:crfn-nofc", what its Compare page opens on) and
    ``sounds`` if given, else those it had); returns the bundle ids. Runs still queued or
    running are refused: a bundle is a result."""
    if claims is not None and not CLAIMS.fullmatch(claims):
        raise BundleError(f"claims {claims!r}: write them as A:B,A:C between fusions")
    if sounds not in (None, "heard", "unheard"):
        raise BundleError(f"sounds {sounds!r}: heard or unheard")
    out = Path(out)
    with store.write() as s:  # writes only the runs' bundle ids
        runs = [s.get(Run, i) for i in run_ids]
        missing = [i for i, r in zip(run_ids, runs, strict=True) if r is None]
        if missing:
            raise BundleError(f"no run with id {', '.join(map(str, missing))}")
        busy = [f"{r.id} ({r.status})" for r in runs if r.status in ("queued", "running")]
        if busy:
            raise BundleError(f"runs {', '.join(busy)} have not ended: bundle finished runs")
        out.mkdir(parents=True, exist_ok=True)
        ids = []
        for run in runs:
            bid = run.bundle_id = bundle_id_of(run)  # so an import here finds the run
            folder = out / bid
            folder.mkdir(exist_ok=True)
            row = {k: getattr(run, k) for k in RUN_FIELDS}
            if row["machine"]:  # the CPU goes with a result; the host's name stays here
                row["machine"] = {k: v for k, v in row["machine"].items() if k != "host"}
            for k in DATES:
                row[k] = row[k].isoformat() if row[k] else None
            _write_json(folder / "run.json", {"bundle_id": bid, **row})
            points = s.execute(
                select(
                    MetricPoint.update,
                    MetricPoint.env_steps,
                    MetricPoint.key,
                    MetricPoint.value,
                    MetricPoint.wall_time,
                )
                .where(MetricPoint.run_id == run.id)
                .order_by(MetricPoint.id)
            )
            _write_points(folder / "points.csv.gz", points)
            q = select(Episode).where(Episode.run_id == run.id).order_by(Episode.id)
            if not all_episodes:
                q = q.where(Episode.kind == "eval", Episode.split == "test")
            with _gzip_text(folder / "episodes.jsonl.gz") as f:
                for e in s.scalars(q):
                    keep = all_episodes or (e.draw == 0 and e.blank is None)
                    f.write(json.dumps(_episode_row(e, keep)) + "\n")
            checkpoints = s.scalars(
                select(Checkpoint).where(Checkpoint.run_id == run.id).order_by(Checkpoint.update)
            )
            _write_json(
                folder / "checkpoints.json",
                [
                    {"update": c.update, "env_steps": c.env_steps, "metrics": c.metrics}
                    for c in checkpoints
                ],  # fmt: skip
            )
            ids.append(bid)
    manifest = out / "manifest.json"
    before = read_manifest(out) if manifest.is_file() else {}
    fields = {"format": FORMAT, "version": VERSION,
              "runs": sorted(set(before.get("runs", [])) | set(ids))}  # fmt: skip
    for name, value in (("title", title), ("claims", claims), ("sounds", sounds)):
        if value or before.get(name):
            fields[name] = value or before[name]
    _write_json(manifest, fields)
    return ids


# ---- import ---------------------------------------------------------------------------------


@dataclass
class _Run:
    """A run of a bundle, checked; its rows once read (None: present here, not read)."""

    bundle_id: str
    columns: dict[str, Any]
    points: _Points | None = None
    episodes: list[tuple] | None = None
    checkpoints: list[dict] | None = None


def import_bundles(
    store: Store, path: Path, tags: list[str] = (), data_dir: Path | None = None
) -> ImportReport:
    """Load every run of the bundle folder ``path``, all of them in one transaction or none;
    runs already in the database (same bundle id) are left as they are. ``tags`` are added to
    imported runs; ``data_dir`` is the folder SoundSpaces data must lie in (AVNAV_DATA).

    Runs are loaded in the order they were created, not the manifest's (bundle ids): a study
    imported into an empty database gets back its run numbers, so its notes stay readable."""
    if data_dir is None:
        from .settings import load_settings

        data_dir = load_settings().data_dir
    tags = _import_tags(tags)
    with Folder.root(Path(path)) as bundle:
        runs = [_run(bundle, bid, tags, data_dir) for bid in _manifest(bundle)["runs"]]
        runs.sort(key=lambda r: (r.columns["created_at"], r.bundle_id))
        with store.read() as s:
            present = _present(s, runs)
        for run in runs:
            if run.bundle_id not in present:  # what is here already is not read again
                _read_rows(bundle, run)
    return _write(store, runs)


def _import_tags(tags) -> list[str]:
    try:
        return _IMPORT_TAGS.validate_python(list(tags))
    except ValidationError as exc:
        raise BundleError(f"import tags {list(tags)}: {_problem(exc)}") from None


def _run(bundle: Folder, bid: str, tags: list[str], data_dir: Path) -> _Run:
    """A run's run.json, checked: its columns as the import writes them."""
    with bundle.folder(bid) as folder:
        shown = folder.shown / "run.json"
        try:
            run = BundleRun.model_validate_json(json_bytes(folder, "run.json"))
        except ValidationError as exc:
            raise BundleError(f"{shown}: {_problem(exc)}") from None
    if run.bundle_id != bid:
        raise BundleError(f"{shown}: bundle_id: {run.bundle_id!r} is not its folder's name")
    _check_config(run, shown, data_dir)
    columns = run.model_dump(exclude={"bundle_id"})
    _refuse_nul(columns, shown)
    columns["tags"] = list(dict.fromkeys([*run.tags, *tags]))
    if len(columns["tags"]) > MAX_TAGS:
        raise BundleError(
            f"{shown}: tags: {len(columns['tags'])} with the import's, more than {MAX_TAGS}"
        )
    return _Run(bid, columns)


def _check_config(run: BundleRun, shown: Path, data_dir: Path) -> None:
    """The config as an API create checks it (strictly: a bundle holds what an export wrote,
    so a value that only converts is not one), and the run's copies of its fields. A run
    trained elsewhere has its script's own settings: checked as the client API checks them."""
    if run.source != "worker":
        try:
            ingest.ExternalRun(run.source, run.bundle_id, run.name, run.config).check()
        except ingest.IngestError as exc:
            raise BundleError(f"{shown}: {exc.problems[0]}") from None
        copies = ingest._copied(run.config)
        for name in CONFIG_COPIES:
            if getattr(run, name) != copies[name]:
                raise BundleError(f"{shown}: {name}: {getattr(run, name)!r} is not its "
                                  f"config's {copies[name]!r}")  # fmt: skip
        return
    try:
        config = RunConfig.model_validate(run.config, strict=True)
        check_data_folder(config, data_dir)
    except ValidationError as exc:
        first, *rest = problems(exc)
        raise BundleError(f"{shown}: {_config_problem(*first)}{_more(rest)}") from None
    except ConfigError as exc:
        raise BundleError(f"{shown}: {_config_problem(*exc.problems[0])}") from None
    for name in CONFIG_COPIES:
        if getattr(run, name) != getattr(config, name):
            raise BundleError(
                f"{shown}: {name}: {getattr(run, name)!r} is not its config's "
                f"{getattr(config, name)!r}"
            )


def _refuse_nul(values: dict, where: object, prefix: str = "") -> None:
    """Postgres' text columns cannot hold a NUL character, which JSON can carry (\\u0000):
    refused here, by field (``machine.host``), rather than by the database as it is written."""
    for name, value in values.items():
        field = f"{prefix}{name}"
        if isinstance(value, dict):  # the config, the machine
            _refuse_nul(value, where, f"{field}.")
        elif isinstance(value, list):  # texts (tags, CPU flags); a path's numbers are skipped
            texts = {i: v for i, v in enumerate(value) if isinstance(v, str)}
            _refuse_nul(texts, where, f"{field}.")
        elif isinstance(value, str) and "\x00" in value:
            raise BundleError(f"{where}: {field}: a NUL character, which a text column cannot hold")


def _config_problem(name: str, message: str) -> str:
    return f"config: {message}" if name == "config" else f"config.{name}: {message}"


def _read_rows(bundle: Folder, run: _Run) -> None:
    with bundle.folder(run.bundle_id) as folder:
        run.points = _read_points(folder)
        run.episodes = _read_episodes(folder)
        run.checkpoints = _read_checkpoints(folder)


def _present(s: Session, runs: list[_Run]) -> dict[str, int]:
    """bundle id -> run id of the bundle's runs this database holds."""
    ids = [r.bundle_id for r in runs]
    return dict(s.execute(select(Run.bundle_id, Run.id).where(Run.bundle_id.in_(ids))).all())


def _write(store: Store, runs: list[_Run]) -> ImportReport:
    """Every run not here yet, in one transaction. Imports of one bundle at once (a double
    click) take turns and the second finds the runs present: on SQLite a write transaction
    waits for the other, on Postgres an advisory lock makes it."""
    report = ImportReport()
    with store.write() as s:
        if s.get_bind().dialect.name == "postgresql":
            s.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_IMPORT_LOCK})
        present = _present(s, runs)
        for run in runs:
            if run.bundle_id in present:
                report.present[run.bundle_id] = present[run.bundle_id]
            elif run.points is None:  # deleted between the two looks
                raise BundleError(f"run {run.bundle_id} left the database during the import")
            else:
                report.imported[run.bundle_id] = _insert(s, run)
    return report


def _insert(s: Session, run: _Run) -> int:
    row = Run(**run.columns, bundle_id=run.bundle_id, cancel_requested=False)
    s.add(row)
    s.flush()
    # In chunks, so that the rows as Python tuples (~200 bytes a point, where _Points holds
    # 28) never outgrow one chunk; rollups merge exactly chunk by chunk. The points keep the
    # times they were written at.
    points = run.points.rows()
    while chunk := list(itertools.islice(points, POINT_CHUNK)):
        _copy_rows(s, "metric_points", _POINT_COLUMNS,
                   ((row.id, k, u, e, v, t) for u, e, k, v, t in chunk))  # fmt: skip
        rollups.after_insert(s, row.id, [(u, e, k, v) for u, e, k, v, _ in chunk])
    _copy_rows(s, "episodes", ("run_id", *EPISODE_ROW), ((row.id, *e) for e in run.episodes))
    for c in run.checkpoints:
        s.add(Checkpoint(run_id=row.id, path="", **c))
    return row.id


def _problem(exc: ValidationError) -> str:
    """A validation error as 'field: what is wrong', after 'item N: ' in a list (numbered from
    1): the first problem, and how many more."""
    first, *rest = exc.errors()
    loc = list(first["loc"])
    item = f"item {loc.pop(0) + 1}: " if loc and isinstance(loc[0], int) else ""
    where = ".".join(map(str, loc))
    message = {"extra_forbidden": "not a field a bundle carries", "missing": "missing"}.get(
        first["type"], first["msg"]
    )
    value = first.get("input")  # a short value, to recognise; a long text is its length's fault
    if isinstance(value, str | int | float | None) and len(repr(value)) <= 40:
        message += f" (got {value!r})"
    return f"{item}{where}: {message}{_more(rest)}" if where else f"{item}{message}{_more(rest)}"


def _more(rest: list) -> str:
    return f" (and {len(rest)} more problems)" if rest else ""


def read_manifest(path: Path) -> dict:
    """The manifest of the bundle folder ``path``, checked (format, version, runs, title)."""
    with Folder.root(Path(path)) as bundle:
        return _manifest(bundle)


def _manifest(bundle: Folder) -> dict:
    shown = bundle.shown / "manifest.json"
    try:
        manifest = json.loads(json_bytes(bundle, "manifest.json"))
    except (ValueError, RecursionError) as exc:  # not JSON, not UTF-8, nested past the stack
        raise BundleError(f"{shown} is not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise BundleError(f"{shown} is not an AVNav Lab bundle manifest")
    version = manifest.get("version")
    if version != VERSION:
        newer = isinstance(version, int) and version > VERSION
        raise BundleError(
            f"{bundle.shown} is bundle format version {version}; this AVNav Lab reads version "
            f"{VERSION}" + (" (upgrade AVNav Lab to import it)" if newer else "")
        )
    _check_runs(manifest.get("runs", []), shown)
    title = manifest.get("title")
    if title is not None and not (isinstance(title, str) and len(title) <= MAX_NAME):
        raise BundleError(f"{shown}: title: not a text of at most {MAX_NAME} characters")
    claims, sounds = manifest.get("claims"), manifest.get("sounds")
    if claims is not None and not (isinstance(claims, str) and CLAIMS.fullmatch(claims)):
        raise BundleError(f"{shown}: claims: not claims A:B between fusions, e.g. crfn:concat")
    if sounds not in (None, "heard", "unheard"):
        raise BundleError(f"{shown}: sounds: {sounds!r} is not heard or unheard")
    return manifest


def _check_runs(runs, shown: Path) -> None:
    """The manifest's runs: names of folders in the bundle, each once (never a path)."""
    if not isinstance(runs, list):
        raise BundleError(f"{shown}: runs: not a list of run folders")
    seen = set()
    for i, bid in enumerate(runs):
        if not (isinstance(bid, str) and BUNDLE_ID.fullmatch(bid)):
            raise BundleError(
                f"{shown}: runs[{i}]: {bid!r} is not a run folder's name (letters, digits, "
                "'_' and '-', at most 32: no path)"
            )
        if bid in seen:
            raise BundleError(f"{shown}: runs[{i}]: {bid!r} is listed twice")
        seen.add(bid)


def _write_json(path: Path, data) -> None:
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def _gzip_text(path: Path, newline: str | None = None) -> io.TextIOWrapper:
    """A gzip text file whose bytes depend on its content alone (no time in its header):
    exporting a run again rewrites the same bytes, so a committed bundle shows no change."""
    raw = gzip.GzipFile(path, "wb", mtime=0)
    return io.TextIOWrapper(raw, encoding="utf-8", newline=newline)


def _write_points(path: Path, rows) -> None:
    with _gzip_text(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(POINT_HEADER)
        for u, e, k, v, t in rows:
            w.writerow((u, e, k, repr(v), repr(t)))


class _Points:
    """A run's metric points as columns: 28 bytes a point, where tuples of Python objects took
    220 (a bundle of short lines would have cost 20 times its inflated size in memory)."""

    def __init__(self):
        self.update, self.env_steps, self.key = array("i"), array("i"), array("i")
        self.value, self.wall_time = array("d"), array("d")
        self.keys: dict[str, int] = {}  # key -> its number, in the order first seen

    def append(self, update: int, env_steps: int, key: str, value: float, wall_time: float):
        self.update.append(update)
        self.env_steps.append(env_steps)
        self.key.append(self.keys.setdefault(key, len(self.keys)))
        self.value.append(value)
        self.wall_time.append(wall_time)

    def rows(self) -> Iterator[tuple[int, int, str, float, float]]:
        """(update, env_steps, key, value, wall_time) of each point, in the file's order."""
        keys = list(self.keys)
        return zip(
            self.update,
            self.env_steps,
            (keys[k] for k in self.key),
            self.value,
            self.wall_time,
            strict=True,
        )


def _read_points(folder: Folder) -> _Points:
    shown = folder.shown / "points.csv.gz"
    rows = csv_rows(folder, "points.csv.gz")
    _, header = next(rows, (1, None))
    if header != list(POINT_HEADER):
        raise BundleError(f"{shown} line 1: header: {header}, expected {list(POINT_HEADER)}")
    points = _Points()
    for number, fields in rows:
        points.append(*_point(fields, f"{shown} line {number}"))
    return points


def _point(fields: list[str], where: str) -> tuple[int, int, str, float, float]:
    if len(fields) != len(POINT_HEADER):
        raise BundleError(f"{where}: {len(fields)} columns, expected {len(POINT_HEADER)}")
    update, env_steps, key, value, wall_time = fields
    if not 0 < len(key) <= MAX_KEY:
        raise BundleError(f"{where}: key: {len(key)} characters, expected 1 to {MAX_KEY}")
    _refuse_nul({"key": key}, where)
    return (
        _count(update, "update", where),
        _count(env_steps, "env_steps", where),
        key,
        _finite(value, "value", where),
        _finite(wall_time, "wall_time", where),
    )


def _count(raw: str, name: str, where: str) -> int:
    try:
        value = int(raw)
    except ValueError:  # also past Python's 4,300 digits
        raise BundleError(f"{where}: {name}: {raw[:40]!r} is not a whole number") from None
    if not 0 <= value <= INT4:
        raise BundleError(f"{where}: {name}: {value} is not in 0 to {INT4:,}")
    return value


def _finite(raw: str, name: str, where: str) -> float:
    try:
        value = float(raw)
    except ValueError:
        raise BundleError(f"{where}: {name}: {raw[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise BundleError(f"{where}: {name}: {raw!r} is not a finite number")
    return value


def _read_episodes(folder: Folder) -> list[tuple]:
    shown = folder.shown / "episodes.jsonl.gz"
    rows = []
    for number, line in lines(folder, "episodes.jsonl.gz"):
        if not line.strip():
            continue
        try:
            record = _EPISODE.model_validate_json(line)
        except ValidationError as exc:
            raise BundleError(f"{shown} line {number}: {_problem(exc)}") from None
        values = record.__dict__
        _refuse_nul(values, f"{shown} line {number}")
        rows.append(tuple(json.dumps(values[c]) if j else values[c] for c, j in _EPISODE_PLAN))
    return rows


def _read_checkpoints(folder: Folder) -> list[dict]:
    shown = folder.shown / "checkpoints.json"
    try:
        rows = _CHECKPOINTS.validate_json(json_bytes(folder, "checkpoints.json"))
    except ValidationError as exc:
        raise BundleError(f"{shown}: {_problem(exc)}") from None
    return [r.model_dump() for r in rows]
