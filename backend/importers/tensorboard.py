"""``avnav import tensorboard DIR``: every folder under DIR holding event files, as a run.

A run gets every scalar of its folder's event files at its step (``simple_value`` summaries,
and scalar tensors as torch's ``SummaryWriter(new_style=True)`` and TF 2 write them), under the
tag's own name, and the HParams plugin's session start info as its config. torch's
``add_hparams`` writes its hparams into a subfolder of the run's folder: such a subfolder is
read as part of its parent's run, not as a run of its own.

Each run is written in one transaction (source "tensorboard", finished once read). Importing
again finds the same runs and adds only the points they lack. ``follow=True`` tails the files
(and new files and folders) every ``poll_s`` seconds, one transaction per poll, the runs
"running" meanwhile, so a run's live stream shows the points as they are written; ``stop``
(a threading.Event), Ctrl-C or a cancel from the dashboard ends it and marks the runs finished
(cancelled for a cancel).
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass, field
from pathlib import Path

from .. import ingest
from ..models import Run
from ..store import Store
from . import (
    ImportReport,
    Progress,
    check_folder,
    cycles_uncollected,
    external_id,
    merge_config,
    run_name,
    shown_path,
)
from .events import EVENT_GLOB, EventFile, Scalars, event_files
from .names import Keys
from .points import Points

SOURCE = "tensorboard"
PEEK_RECORDS = 16  # records read to tell an add_hparams subfolder from a run of its own


@dataclass
class _Run:
    folder: Path
    shown: str
    folders: list[Path]  # its own, then add_hparams subfolders read into it
    scalars: Scalars = field(default_factory=Scalars)
    files: dict[Path, EventFile] = field(default_factory=dict)
    points: Points | None = None
    run_id: int | None = None
    status: str = "running"

    def records(self):
        """The new records of every event file of the run (files appearing since included)."""
        for folder in self.folders:
            for path in event_files(folder):
                if path not in self.files:
                    self.files[path] = EventFile(path)
                yield from self.files[path].records_after()

    def notes(self, root: Path, given: Path | str, final: bool) -> list[str]:
        out = []
        for path, f in self.files.items():
            where = shown_path(path, root, given)
            if f.broken:
                out.append(
                    f"{where}: {f.broken}: the {f.records:,} frames before it are "
                    "imported, the rest of the file is not"
                )
            elif f.cut and final:
                out.append(
                    f"{where}: cut in the middle of a frame at byte {f.offset:,} (a writer "
                    f"killed while writing?): the {f.records:,} frames before are imported"
                )
        return out + self.scalars.notes(self.shown) + (self.points.notes() if self.points else [])


def _peek(folder: Path) -> str | None:
    """What ``folder``'s first records say it is: "hparams" (an add_hparams subfolder: an
    HParams session start, whose hparams and metrics belong to the run of the folder above),
    "run", or None while its files hold no summary yet."""
    summaries = False
    for path in event_files(folder):
        peek = Scalars()
        for _ in peek.rows(itertools.islice(EventFile(path).records_after(), PEEK_RECORDS)):
            summaries = True
        if peek.hparams:
            return "hparams"
        summaries = summaries or bool(peek.others)
    return "run" if summaries else None


def find_runs(
    root: Path, known: dict[Path, _Run] | None = None, wait: bool = False
) -> dict[Path, list[Path]]:
    """Run folder -> the folders whose events are its. ``known`` runs keep theirs; with
    ``wait``, a new subfolder of a run whose files hold no summary yet is left for later (it
    may be an add_hparams folder being written)."""
    known = known or {}
    runs: dict[Path, list[Path]] = {}
    taken = {f for r in known.values() for f in r.folders}
    for folder in sorted({p.parent for p in root.rglob(EVENT_GLOB) if p.is_file()}):
        if folder in known:
            runs[folder] = known[folder].folders
            continue
        if folder in taken:
            continue
        if folder.parent in runs and folder != root:
            kind = _peek(folder)
            if kind == "hparams":
                runs[folder.parent].append(folder)
                continue
            if kind is None and wait:
                continue
        runs[folder] = [folder]
    return runs


def _name(name: str | None, folder: Path, root: Path, many: bool) -> str:
    rel = "" if folder == root else str(folder.relative_to(root))
    if name:
        return run_name(f"{name}/{rel}" if many and rel else name, name)
    return run_name(rel or root.name, root.name)


def import_folder(
    store: Store,
    folder: Path,
    *,
    name: str | None = None,
    tags=(),
    follow: bool = False,
    poll_s: float = 1.0,
    stop: threading.Event | None = None,
    progress: Progress = None,
) -> ImportReport:
    """Import (or, with ``follow``, keep importing) every event folder under ``folder``."""
    given = folder
    root = check_folder(folder)
    found = find_runs(root)
    if not found:
        raise ValueError(
            f"{given}: no TensorBoard event files ({EVENT_GLOB}) in it or in its subfolders"
        )
    report = ImportReport()
    runs: dict[Path, _Run] = {}
    many = len(found) > 1

    def add_new(found: dict[Path, list[Path]]) -> None:
        for path, folders in found.items():
            if path not in runs:
                shown = shown_path(path, root, given)
                runs[path] = _Run(path, shown, folders)
                runs[path].points = Points(Keys(), shown, progress)

    def poll(r: _Run, final: bool) -> None:
        """Read what is new in ``r``'s files into its run, in one transaction (rolled back
        whole: the files are read from where they were again next time)."""
        offsets = {p: (f.offset, f.records, f.broken) for p, f in r.files.items()}
        try:
            with cycles_uncollected(), store.write() as s:
                run, created = _open(s, r)
                r.points.write(s, run.id, r.scalars.rows(r.records()))
                if created and not follow and not r.scalars.hparams and not r.points.read:
                    raise _Empty
                merge_config(run, r.scalars.hparams)
                if follow and run.cancel_requested and r.status == "running":
                    r.status = "cancelled"  # asked on the dashboard: its following ends
                if final or not follow or r.status != "running":
                    ending = "finished" if r.status == "running" else r.status
                    if created or run.status != ending:
                        ingest.finish(s, run, ending)
        except BaseException:
            r.points.rollback()
            for path, f in r.files.items():
                f.offset, f.records, f.broken = offsets.get(path, (0, 0, None))
            raise
        r.run_id = run.id
        report.add(r.shown, run.id, created)
        r.points.commit(report, r.shown)

    def _open(s, r: _Run) -> tuple[Run, bool]:
        if r.run_id is not None:
            return ingest.locked_run(s, r.run_id), False
        spec = ingest.ExternalRun(
            SOURCE, external_id("tb:", r.folder), _name(name, r.folder, root, many), tags=list(tags)
        )
        run, created = ingest.open_run(s, spec, "running" if follow else "finished")
        if follow and run.status != "running":  # followed again: it runs until stopped
            run.status, run.error, run.finished_at = "running", None, None
            run.cancel_requested = False
        return run, created

    add_new(found)
    if not follow:
        for r in runs.values():
            try:
                poll(r, final=True)
            except _Empty:
                report.skip(f"{r.shown}: no scalars in its event files: no run made")
            for note in r.notes(root, given, final=True):
                report.skip(note)
        return report

    stop = stop or threading.Event()
    try:
        while True:
            for r in list(runs.values()):
                if r.status == "running":
                    poll(r, final=False)
            if stop.is_set() or all(r.status != "running" for r in runs.values()):
                break
            if stop.wait(poll_s):
                break
            add_new(find_runs(root, runs, wait=True))
    except KeyboardInterrupt:
        pass  # Ctrl-C ends following: what is in the files now is read, the runs finished
    for r in runs.values():
        poll(r, final=True)
        for note in r.notes(root, given, final=True):
            report.skip(note)
    return report


class _Empty(Exception):
    """A folder whose event files hold no scalar: its run is not made (rolled back)."""
