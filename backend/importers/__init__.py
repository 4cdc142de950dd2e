"""Importers of runs trained elsewhere: TensorBoard event folders (``tensorboard.py``) and
SoundSpaces ``ss_baselines`` model folders (``soundspaces.py``), on top of ``backend/ingest.py``.

Each run is written in one transaction: an import that fails part-way leaves nothing of that
run. What could not be read (a file cut mid-record, a NaN, a duplicated episode, a checkpoint
that needs habitat) is left out and listed in the report's ``skipped``, naming the file, tag or
key; the rest is imported. Importing a folder again finds the same runs (their key is derived
from the folder's resolved path) and writes only what they do not have yet. docs/TRACKING.md
describes both importers.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .. import ingest
from ..inputs import MAX_NAME
from ..models import Run

# A callback for a long import's progress (the CLI prints it on stderr).
Progress = Callable[[str], None] | None


@dataclass
class ImportReport:
    """What an import did: per run folder its run id, whether the run was made now, the points
    and episodes written; and what was not read, and why."""

    runs: dict[str, int] = field(default_factory=dict)  # folder -> run id
    created: dict[str, bool] = field(default_factory=dict)  # folder -> made by this import
    run_points: dict[str, int] = field(default_factory=dict)  # folder -> points written
    run_episodes: dict[str, int] = field(default_factory=dict)  # folder -> episodes written
    points: int = 0  # written, all runs
    points_present: int = 0  # read but already stored (a re-import): not written again
    episodes: int = 0
    skipped: list[str] = field(default_factory=list)

    def add(self, folder: str, run_id: int, created: bool) -> None:
        self.runs[folder] = run_id
        self.created.setdefault(folder, created)
        self.run_points.setdefault(folder, 0)
        self.run_episodes.setdefault(folder, 0)

    def count(self, folder: str, points: int = 0, present: int = 0, episodes: int = 0) -> None:
        self.run_points[folder] = self.run_points.get(folder, 0) + points
        self.run_episodes[folder] = self.run_episodes.get(folder, 0) + episodes
        self.points += points
        self.points_present += present
        self.episodes += episodes

    def skip(self, text: str) -> None:
        if text not in self.skipped:
            self.skipped.append(text)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_folder(folder: Path | str) -> Path:
    """The folder to import, resolved; a ValueError of one line if it is not one."""
    path = Path(folder).expanduser()
    if not path.exists():
        raise ValueError(f"{folder}: no such folder")
    if not path.is_dir():
        raise ValueError(f"{folder}: not a folder")
    return path.resolve()


def external_id(prefix: str, folder: Path) -> str:
    """A run's key from its folder's resolved path: the same folder finds the same run again."""
    return prefix + hashlib.sha1(str(folder.resolve()).encode()).hexdigest()[:32]


def run_name(base: str | None, default: str) -> str:
    """``--name`` (the folder's name without one), within the runs table's name column."""
    name = (base or default or "imported run").replace("\x00", "")
    return name[:MAX_NAME]


def shown_path(path: Path, root: Path, given: Path | str) -> str:
    """A path as the report names it: under the folder the user gave, as they gave it."""
    try:
        rel = path.relative_to(root)
    except ValueError:
        return str(path)
    return str(Path(given) / rel) if str(rel) != "." else str(given)


def merge_config(run: Run, settings: dict) -> None:
    """Add ``settings`` to an imported run's config (found after its run was opened: hparams
    further in its files, a SoundSpaces folder's x axes), with the columns copied from it."""
    config = {**(run.config or {}), **settings}
    if config == run.config:
        return
    ingest.ExternalRun(run.source, run.external_id, run.name, config).check()
    run.config = config
    for column, value in ingest._copied(config).items():
        setattr(run, column, value)


@contextlib.contextmanager
def cycles_uncollected() -> Iterator[None]:
    """Python's cycle collector off while an import builds its points (tuples and lists that
    hold no cycles): collecting every few hundred allocations took 40 % of importing a million
    scalars (15.4 s with it, 9.2 s without, docs/BENCHMARKS.md "Imports")."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
