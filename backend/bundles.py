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
"""

from __future__ import annotations

import csv
import gzip
import hashlib
import json
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from sqlalchemy import DateTime, select

from . import rollups
from .models import Checkpoint, Episode, MetricPoint, Run
from .store import Store, _insert_episodes, _insert_points

FORMAT = "avnav-bundle"
VERSION = 1
# Columns of a run that say where and how it ran on this machine, not what it found: a bundle
# leaves them out (an imported run gets its own bundle id and no folder). Every other column of
# the runs table travels, so a new one is exported without touching this file.
LOCAL = (
    "id", "sweep_id", "heartbeat_at", "worker_id", "cancel_requested", "run_dir",
    "recording_path", "archived_at", "bundle_id", "phase", "eta_seconds", "trained_seconds",
)  # fmt: skip
RUN_FIELDS = tuple(c.name for c in Run.__table__.columns if c.name not in LOCAL)
DATES = tuple(n for n in RUN_FIELDS if isinstance(Run.__table__.c[n].type, DateTime))
EPISODE_SKIP = ("id", "run_id")
HEAVY = ("trajectory", "shortest_path")
POINT_HEADER = ("update", "env_steps", "key", "value", "wall_time")


class BundleError(ValueError):
    """A bundle that cannot be read or imported; the message says why."""


@dataclass
class ImportReport:
    imported: dict[str, int] = field(default_factory=dict)  # bundle id -> new run id
    present: dict[str, int] = field(default_factory=dict)  # bundle id -> run id already there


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
) -> list:
    """Write one bundle folder per run under ``out`` (and the manifest, with ``title`` if
    given, else the one it had); returns the bundle ids. Runs still queued or running are
    refused: a bundle is a result."""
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
            with gzip.open(folder / "episodes.jsonl.gz", "wt", encoding="utf-8") as f:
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
    if title or before.get("title"):
        fields["title"] = title or before["title"]
    _write_json(manifest, fields)
    return ids


def import_bundles(store: Store, path: Path, tags: list[str] = ()) -> ImportReport:
    """Load every run of the bundle folder ``path`` (one transaction per run); runs already in
    the database (same bundle id) are left as they are. ``tags`` are added to imported runs.

    Runs are loaded in the order they were created, not the manifest's (bundle ids): a study
    imported into an empty database gets back its run numbers, so its notes stay readable."""
    path = Path(path)
    runs = [(path / bid, _read_json(path / bid / "run.json"))
            for bid in read_manifest(path).get("runs", [])]  # fmt: skip
    runs.sort(key=lambda r: (r[1].get("created_at") or "", r[0].name))
    report = ImportReport()
    for folder, run_json in runs:
        bid = run_json.get("bundle_id")
        if bid != folder.name:
            raise BundleError(f"{folder / 'run.json'}: bundle_id {bid!r} is not its folder name")
        with store.read() as s:
            existing = s.scalar(select(Run.id).where(Run.bundle_id == bid))
        if existing is not None:
            report.present[bid] = existing
            continue
        points = _read_points(folder / "points.csv.gz")
        episodes = _read_episodes(folder / "episodes.jsonl.gz")
        checkpoints = _read_json(folder / "checkpoints.json")
        with store.write() as s:
            # A field a bundle lacks (written before the column existed) takes its default.
            row = {k: run_json[k] for k in RUN_FIELDS if k in run_json}
            for k in DATES:
                row[k] = datetime.fromisoformat(row[k]) if row.get(k) else None
            row["tags"] = list(dict.fromkeys([*(row.get("tags") or []), *tags]))
            run = Run(**row, bundle_id=bid, cancel_requested=False)
            s.add(run)
            s.flush()
            by_time: dict[float, list] = {}  # the points keep the times they were written at
            for p in points:
                by_time.setdefault(p[4], []).append(p[:4])
            for wall_time, rows in by_time.items():
                _insert_points(s, run.id, rows, wall_time)
            rollups.after_insert(s, run.id, [p[:4] for p in points])
            try:
                _insert_episodes(s, run.id, episodes)
            except ValueError as exc:  # a field the record requires is missing
                raise BundleError(f"{folder / 'episodes.jsonl.gz'}: {exc}") from None
            for c in checkpoints:
                s.add(Checkpoint(run_id=run.id, path="", **c))
            report.imported[bid] = run.id
    return report


def _write_json(path: Path, data) -> None:
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise BundleError(f"{path} is missing: not a complete bundle") from None
    except json.JSONDecodeError as exc:
        raise BundleError(f"{path} is not valid JSON ({exc})") from None


def read_manifest(path: Path) -> dict:
    """The manifest of the bundle folder ``path``, checked (format, version)."""
    if not path.is_dir():
        raise BundleError(f"{path} is not a folder (give the folder `avnav bundle export` wrote)")
    manifest = _read_json(path / "manifest.json")
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise BundleError(f"{path / 'manifest.json'} is not an AVNav Lab bundle manifest")
    version = manifest.get("version")
    if version != VERSION:
        newer = isinstance(version, int) and version > VERSION
        raise BundleError(
            f"{path} is bundle format version {version}; this AVNav Lab reads version {VERSION}"
            + (" (upgrade AVNav Lab to import it)" if newer else "")
        )
    return manifest


def _write_points(path: Path, rows) -> None:
    with gzip.open(path, "wt", encoding="utf-8", newline="") as f:
        w = csv.writer(f)
        w.writerow(POINT_HEADER)
        for u, e, k, v, t in rows:
            w.writerow((u, e, k, repr(v), repr(t)))


def _read_points(path: Path) -> list[tuple[int, int, str, float, float]]:
    try:
        with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            rows = [(int(u), int(e), k, float(v), float(t)) for u, e, k, v, t in reader]
    except FileNotFoundError:
        raise BundleError(f"{path} is missing: not a complete bundle") from None
    except (OSError, ValueError) as exc:
        raise BundleError(f"{path} cannot be read ({exc})") from None
    if header != list(POINT_HEADER):
        raise BundleError(f"{path}: unexpected header {header}")
    return rows


def _read_episodes(path: Path) -> list[dict]:
    columns = {c.name for c in Episode.__table__.columns} - set(EPISODE_SKIP)
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            rows = [json.loads(line) for line in f if line.strip()]
    except FileNotFoundError:
        raise BundleError(f"{path} is missing: not a complete bundle") from None
    except (OSError, ValueError) as exc:
        raise BundleError(f"{path} cannot be read ({exc})") from None
    for i, row in enumerate(rows):
        unknown = set(row) - columns
        if unknown:
            raise BundleError(f"{path} line {i + 1}: unknown episode fields {sorted(unknown)}")
    return rows
