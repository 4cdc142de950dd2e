"""``avnav import soundspaces D``: one SoundSpaces ``ss_baselines`` model folder, as one run.

What D holds (its MODEL_DIR) and what is read of it:

* ``D/tb/events.out.tfevents.*``: training curves against frames (Environment/*, Policy/*,
  Metrics/*) and evaluation curves ``{split}/{measure}`` whose x is a checkpoint index. Names
  map to ours through names.py. An index becomes the frames of the checkpoint, when every
  checkpoint the curve uses says its step (``extra_state.step``, as the DD-PPO and SAVi
  trainers save it); otherwise the curve keeps the index and ``config["x_axis"][key]`` says so.
* ``D/tb/{split}_stats_{seed}.json`` (also directly in D): one evaluation's episodes, keyed
  ``"<scene path>,<episode id>"``. Stored as episodes of that split with episode id
  ``"<scene>,<episode id>"`` (scene: the folder after ``scene_datasets/<dataset>/``, as
  SoundSpaces names scenes), so the same episode has the same id in every method's folder
  and comparisons pair them. One D is one trained model: several seeds' files of a split are
  evaluation draws of it (draw = the seed), averaged per episode as our own draws are.
* ``D/data/ckpt.N.pth``: index, step, parameter count, as the run's checkpoints (no weights
  are kept). Read with ``torch.load(weights_only=True)``; the config it pickles is a habitat
  class: it is read as plain settings without its class (never run) and left out, noted.
* ``D/train.log``: ``update: N  fps: F`` as ``perf/fps`` at the update's frames (its
  ``frames:`` line), the config dump's SEED and TRAINER_NAME.

``overrides`` (``--set``) set the config: method (the Table 1 label), seed, sounds, dataset,
anything else; ``checkpoint=N`` says which checkpoint the stats files evaluated (their
episodes' ``checkpoint_update``). Everything is written in one transaction; importing D again
adds only what its run lacks.
"""

from __future__ import annotations

import collections
import json
import pickle
import re
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from sqlalchemy import delete

from .. import ingest
from ..models import Checkpoint
from ..store import Store
from . import (
    ImportReport,
    Progress,
    check_folder,
    cycles_uncollected,
    external_id,
    merge_config,
    run_name,
)
from .events import EVENT_GLOB, EventFile, Scalars
from .names import (
    EVAL_TAG,
    LOG_CONFIG,
    LOG_FPS,
    LOG_FPS_KEY,
    LOG_FRAMES,
    STATS_FIELDS,
    STATS_FILE,
    STATS_WHOLE,
    Keys,
    eval_key,
    sounds_of_split,
    train_key,
)
from .points import Points

SOURCE = "soundspaces"
NO_STEPS = "checkpoint index (the checkpoints do not say their step)"
NO_FRAMES = "update (train.log gives no frames for it)"
CHECKPOINT = re.compile(r"^ckpt\.(\d+)\.pth$")
UNSUPPORTED = re.compile(r"Unsupported global: GLOBAL (\S+)")
MAX_STUBS = 20  # classes a checkpoint may need that are read as plain settings


@dataclass
class _Checkpoint:
    index: int
    path: Path
    step: int | None = None
    parameters: int | None = None


@dataclass
class _Log:
    fps: list[tuple[int, float, float]] = field(default_factory=list)  # (update, fps, time)
    frames: dict[int, int] = field(default_factory=dict)  # update -> frames
    settings: dict[str, Any] = field(default_factory=dict)


def _whole(value) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return None


def _load(path: Path):
    """``torch.load(weights_only=True)``, with each class it refuses (a habitat Config, a
    yacs CfgNode) read as a plain mapping: (the checkpoint, the classes so read)."""
    import torch

    stubs: list[str] = []
    while True:
        try:
            with torch.serialization.safe_globals([(collections.OrderedDict, n) for n in stubs]):
                return torch.load(path, map_location="cpu", weights_only=True), stubs
        except pickle.UnpicklingError as exc:
            found = UNSUPPORTED.search(str(exc))
            if found is None or found.group(1) in stubs or len(stubs) >= MAX_STUBS:
                raise
            stubs.append(found.group(1))


def _tensors(value, depth: int = 0) -> int:
    import torch

    if isinstance(value, torch.Tensor):
        return value.numel()
    if isinstance(value, dict) and depth < 32:  # a state_dict is flat; deeper is not weights
        return sum(_tensors(v, depth + 1) for v in value.values())
    return 0


def read_checkpoints(folder: Path, shown: str, skip, progress: Progress) -> dict[int, _Checkpoint]:
    """index -> what each ``ckpt.N.pth`` says of itself (step, parameters), the unreadable
    ones kept with their index only and noted."""
    found = sorted(
        (int(m.group(1)), p)
        for p in (folder.iterdir() if folder.is_dir() else [])
        if (m := CHECKPOINT.match(p.name)) and p.is_file()
    )
    out = {}
    for index, path in found:
        where = f"{shown}/data/{path.name}"
        ckpt = out[index] = _Checkpoint(index, path)
        if progress:
            progress(f"{where}: reading")
        try:
            data, stubs = _load(path)
        except pickle.UnpicklingError as exc:
            reason = str(exc).split("WeightsUnpickler error:")[-1].strip().splitlines()[0]
            if "Unsupported global" in reason:  # a class it cannot read even as settings
                skip(
                    f"{where}: torch.load(weights_only=True) refuses it ({reason[:160]}): "
                    "its step and parameters are unknown"
                )
            else:
                skip(f"{where}: not a readable checkpoint ({reason[:160]})")
            continue
        except Exception as exc:  # a damaged file: torch's zip reader, EOF, ...
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            skip(f"{where}: not a readable checkpoint ({text[:160]})")
            continue
        if stubs:
            skip(
                f"{where}: its config is a {', '.join(stubs)}, which needs habitat to unpickle: "
                "not read (its weights and extra_state were)"
            )
        if not isinstance(data, dict):
            skip(f"{where}: not a checkpoint dict (a {type(data).__name__})")
            continue
        extra = data.get("extra_state")
        step = _whole(extra.get("step")) if isinstance(extra, dict) else None
        ckpt.step = step if step is not None and 0 <= step <= ingest.MAX_STEP else None
        ckpt.parameters = _tensors(data.get("state_dict", {})) or None
    return out


def _log_time(line: str) -> float:
    """The time of a habitat logger line ("2020-08-13 10:27:56,543 ..."), else now."""
    try:
        return datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()
    except ValueError:
        return time.time()


def read_log(path: Path) -> _Log:
    """fps per update, frames per update and the config dump's settings of train.log."""
    log = _Log()
    if not path.is_file():
        return log
    in_config = False
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if in_config and line[:1].isdigit():  # the next logger line: the dump has ended
                in_config = False
            if (m := LOG_FPS.search(line)) is not None:
                log.fps.append((int(m.group(1)), float(m.group(2)), _log_time(line)))
            elif (m := LOG_FRAMES.search(line)) is not None:
                log.frames[int(m.group(1))] = int(m.group(2))
            elif "config: " in line and not log.settings:
                in_config = True
                line = line.split("config: ", 1)[1]
            if in_config:  # yacs' dump: top-level settings start the line
                key, sep, value = line.rstrip("\n").partition(": ")
                if key in LOG_CONFIG and sep:
                    try:
                        log.settings[LOG_CONFIG[key]] = json.loads(value)
                    except json.JSONDecodeError:
                        log.settings[LOG_CONFIG[key]] = value
    return log


class _Object(dict):
    duplicates: list[str]


def _pairs(pairs):
    obj = _Object()
    obj.duplicates = []
    for key, value in pairs:
        if key in obj:
            obj.duplicates.append(key)
        obj[key] = value
    return obj


def scene_name(scene: str) -> str:
    """A scene path as SoundSpaces names the scene: the folder after scene_datasets/<dataset>/
    (data/scene_datasets/replica/apartment_0/habitat/mesh_semantic.ply -> apartment_0), else
    the file's name without its extension, else the text as it is."""
    parts = scene.replace("\\", "/").split("/")
    if "scene_datasets" in parts:
        i = parts.index("scene_datasets")
        if i + 2 < len(parts):
            return parts[i + 2]
    last = parts[-1]
    return last.rsplit(".", 1)[0] if "." in last and len(parts) > 1 else scene


@dataclass
class _Stats:
    path: Path
    split: str  # the file's split name (val, test_multiple_unheard, ...)
    base: str  # train, val or test
    seed: int
    sounds: str | None


def find_stats(root: Path, shown: str, skip) -> list[_Stats]:
    """The stats files in D/tb (and D): their split, seed and what the split says of sounds."""
    out: list[_Stats] = []
    seen: dict[tuple[str, int], str] = {}  # (base split, seed) -> the file read for it
    for folder in (root / "tb", root):
        for path in sorted(folder.glob("*_stats_*.json")) if folder.is_dir() else []:
            m = STATS_FILE.match(path.name)
            where = str(path).replace(str(root), shown, 1)
            if m is None or not path.is_file() or int(m.group("seed")) > ingest.MAX_STEP:
                skip(
                    f"{where}: not a {{split}}_stats_{{seed}}.json file of an evaluation: not read"
                )
                continue
            split, base, seed = m.group("split"), m.group("base"), int(m.group("seed"))
            if (base, seed) in seen:  # val_stats_0 and val_telephone_stats_0: one would shadow
                skip(f"{where}: {seen[base, seed]} is this run's {base} evaluation of seed {seed}"
                     ": not read (import the other as a run of its own)")  # fmt: skip
                continue
            seen[base, seed] = path.name
            out.append(_Stats(path, split, base, seed, sounds_of_split(split)))
    return out


def read_stats(stats: _Stats, where: str, run, sounds: str, checkpoint, update: int, skip):
    """The episode rows of one stats file (checked), noting what was left out."""
    try:
        data = json.loads(stats.path.read_text(encoding="utf-8"), object_pairs_hook=_pairs)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        skip(f"{where}: not readable as JSON ({exc}): no episodes from it")
        return []
    if not isinstance(data, dict):
        skip(f"{where}: not an object of episodes: no episodes from it")
        return []
    rows, ids, problems, unused = [], {}, [], set()
    for key in dict.fromkeys(data.duplicates):
        problems.append(f"episode {ingest.shown(key, 120)} appears more than once: left out")
    if stats.base == "train":
        skip(f"{where}: train episodes are not evaluations: not imported")
        return []
    for key, value in data.items():
        if key in data.duplicates:
            continue
        if not isinstance(value, dict):
            problems.append(f"episode {ingest.shown(key, 120)}: not an object of measures")
            continue
        if getattr(value, "duplicates", None):
            problems.append(
                f"episode {ingest.shown(key, 120)}: {', '.join(value.duplicates)} given twice: "
                "left out"
            )
            continue
        scene, comma, episode = key.rpartition(",")
        short = scene_name(scene) if comma else ""
        row: dict[str, Any] = {
            "episode_id": f"{short},{episode}" if comma else key,
            "scene_id": short,
            "split": stats.base,
            "sounds": sounds,
            "draw": stats.seed,
            "checkpoint_update": checkpoint,
            "update": update,
        }
        bad = None
        for name, value_ in value.items():
            ours = STATS_FIELDS.get(name)
            if ours is None:
                unused.add(name)
                continue
            if isinstance(value_, bool):
                value_ = float(value_)
            if ours in STATS_WHOLE:
                whole = _whole(value_)
                if whole is None and value_ is not None:
                    bad = f"{name} {ingest.shown(value_, 20)} is not a whole number"
                    break
                value_ = whole
            row[ours] = value_
        if bad:
            problems.append(f"episode {ingest.shown(key, 120)}: {bad}: left out")
            continue
        if row["episode_id"] in ids:
            problems.append(
                f"episode {ingest.shown(key, 120)} is {ingest.shown(row['episode_id'])}, "
                f"as {ingest.shown(ids[row['episode_id']])}: both left out"
            )
            rows = [r for r in rows if r["episode_id"] != row["episode_id"]]
            continue
        ids[row["episode_id"]] = key
        checked, why = ingest.check_episode(row, run)
        if checked is None:
            problems += [f"{p}: left out" for p in why]
        else:
            rows.append(checked)
    for p in problems[:20]:
        skip(f"{where}: {p}")
    if len(problems) > 20:
        skip(f"{where}: and {len(problems) - 20} more episodes left out")
    if unused:
        skip(f"{where}: {', '.join(sorted(unused))} not stored (no episode field holds them)")
    return rows


def _eval_rows(
    evals: dict, ckpts: dict[int, _Checkpoint], x_axis: dict[str, str], kept: dict | None = None
):
    """The evaluation curves' points, each curve's index -> frames when every checkpoint it
    uses says its step (else its index, named in ``x_axis``). ``kept``: a re-import's run
    config's x_axis; a curve stays on the axis it was first imported on (frames, unless
    named there), and a point whose checkpoint cannot say its frames now waits for a later
    import rather than landing at its index."""
    splits: dict[str, set[str]] = {}
    for split, _ in evals:
        splits.setdefault(EVAL_TAG.match(f"{split}/x").group("base"), set()).add(split)
    for (split, measure), rows in evals.items():
        base = EVAL_TAG.match(f"{split}/x").group("base")
        key = eval_key(base if len(splits[base]) == 1 else split, measure)
        steps = {i: ckpts[i].step if i in ckpts else None for i, _, _ in rows}
        mapped = all(s is not None for s in steps.values())
        if kept is not None:  # the axis chosen at the first import
            mapped = key not in kept
        if not mapped:
            x_axis[key] = NO_STEPS
        for index, value, wall in rows:
            if not mapped:
                yield key, index, value, wall
            elif steps[index] is not None:
                yield key, steps[index], value, wall


def import_folder(
    store: Store,
    folder: Path,
    *,
    name: str | None = None,
    overrides: dict | None = None,
    tags=(),
    progress: Progress = None,
) -> ImportReport:
    """Import the ss_baselines model folder ``folder`` as one run (see the module's doc)."""
    given = str(folder)
    root = check_folder(folder)
    overrides = dict(overrides or {})
    chosen = overrides.pop("checkpoint", None)
    if chosen is not None:
        if _whole(chosen) is None or _whole(chosen) < 0:
            raise ValueError(f"--set checkpoint={chosen}: a checkpoint's index N (ckpt.N.pth)")
        chosen = _whole(chosen)
    if overrides.get("sounds", "heard") not in ("heard", "unheard"):
        raise ValueError(f"--set sounds={overrides['sounds']}: heard or unheard")
    if "seed" in overrides and _whole(overrides["seed"]) is None:
        raise ValueError(f"--set seed={overrides['seed']}: a whole number")
    tb, data, log_path = root / "tb", root / "data", root / "train.log"
    if not (tb.is_dir() or data.is_dir() or log_path.is_file()):
        raise ValueError(
            f"{given}: not an ss_baselines model folder (no tb/, data/ or train.log in it)"
        )
    report = ImportReport()
    skip = report.skip
    if not tb.is_dir():
        skip(f"{given}/tb: not there: no curves and no stats files from it")
    ckpts = read_checkpoints(data, given, skip, progress)
    log = read_log(log_path)
    stats = find_stats(root, given, skip)

    config: dict[str, Any] = {}
    if "trainer" in log.settings:
        config["trainer"] = str(log.settings["trainer"])
        config["method"] = config["trainer"]
    seeds = sorted({s.seed for s in stats})
    if _whole(log.settings.get("seed")) is not None:
        config["seed"] = _whole(log.settings["seed"])
    elif len(seeds) == 1:
        config["seed"] = seeds[0]
    said = {s.sounds for s in stats if s.sounds}
    config["sounds"] = said.pop() if len(said) == 1 else "heard"
    config.update(overrides)
    sounds = config["sounds"]

    evals: dict[tuple[str, str], list] = {}

    def training(rows):
        """Training rows through; evaluation rows (x: a checkpoint index) kept for later."""
        for tag, step, value, wall in rows:
            m = EVAL_TAG.match(tag)
            if m is None:
                yield tag, step, value, wall
            else:
                evals.setdefault((m.group("split"), m.group("measure")), []).append(
                    (step, value, wall)
                )

    scalars = Scalars()
    points = Points(Keys(train_key), given, progress)
    files = [EventFile(p) for p in sorted(tb.rglob(EVENT_GLOB)) if p.is_file()]
    if tb.is_dir() and not files:
        skip(f"{given}/tb: no event files ({EVENT_GLOB}): no curves")

    def records():
        for f in files:
            yield from f.records_after()

    spec = ingest.ExternalRun(
        SOURCE, external_id("ss:", root), run_name(name, root.name), config, list(tags)
    )
    try:
        with cycles_uncollected(), store.write() as s:
            run, created = ingest.open_run(s, spec, "finished")
            if not created and any(run.config.get(k) != v for k, v in config.items()):
                skip(
                    f"{given}: already imported as run {run.id} with other settings: its settings "
                    "are kept (delete the run to import the folder with these)"
                )
            points.write(s, run.id, training(scalars.rows(records())))
            x_axis: dict[str, str] = {}
            kept = None if created else dict(run.config.get("x_axis") or {})
            points.write(s, run.id, _eval_rows(evals, ckpts, x_axis, kept))
            fps_mapped = all(u in log.frames for u, _, _ in log.fps)
            if kept is not None:
                fps_mapped = LOG_FPS_KEY not in kept
            if log.fps and not fps_mapped:
                x_axis[LOG_FPS_KEY] = NO_FRAMES
            points.write(
                s,
                run.id,
                (
                    (LOG_FPS_KEY, log.frames[u] if fps_mapped else u, fps, when)
                    for u, fps, when in log.fps
                    if not fps_mapped or u in log.frames  # frames not logged yet: a later import
                ),
            )
            for c in ckpts.values():
                at = c.step if c.step is not None else c.index
                s.execute(
                    delete(Checkpoint).where(Checkpoint.run_id == run.id, Checkpoint.update == at)
                )
                metrics = {"index": float(c.index)}
                if c.parameters is not None:
                    metrics["parameters"] = float(c.parameters)
                s.add(
                    Checkpoint(
                        run_id=run.id, update=at, env_steps=at, path=str(c.path), metrics=metrics
                    )
                )
            if chosen is not None and chosen not in ckpts:
                skip(
                    f"{given}: --set checkpoint={chosen}: there is no data/ckpt.{chosen}.pth: "
                    "its index is kept as the evaluated checkpoint"
                )
            evaluated = None
            if chosen is not None:
                c = ckpts.get(chosen)
                evaluated = c.step if c is not None and c.step is not None else chosen
            s.flush()
            s.refresh(run, ["update"])
            update = evaluated if evaluated is not None else run.update
            episodes = 0
            for st in stats:
                where = str(st.path).replace(str(root), given, 1)
                if st.sounds and st.sounds != sounds:
                    skip(
                        f"{where}: its split says {st.sounds} sounds, the run is {sounds}: not "
                        "imported (import it from a folder of its own, or --set sounds)"
                    )
                    continue
                rows = read_stats(st, where, run, sounds, evaluated, update, skip)
                episodes += ingest.add_episodes(s, run, rows)
            if created and not (points.read or episodes or ckpts):
                raise _Empty  # nothing readable: no run (rolled back)
            if created:
                merge_config(run, {"x_axis": x_axis} if x_axis else {})
            if created or run.status != "finished":
                ingest.finish(s, run, "finished")
    except _Empty:
        report.skip(f"{given}: nothing readable in it: no run made")
        return report
    for note in [*scalars.notes(f"{given}/tb"), *points.notes()]:
        skip(note)
    for f in files:
        where = str(f.path).replace(str(root), given, 1)
        if f.broken:
            skip(
                f"{where}: {f.broken}: the {f.records:,} frames before it are imported, the "
                "rest of the file is not"
            )
        elif f.cut:
            skip(
                f"{where}: cut in the middle of a frame at byte {f.offset:,} (a trainer "
                f"killed while writing?): the {f.records:,} frames before are imported"
            )
    report.add(given, run.id, created)
    points.commit(report, given)
    report.count(given, episodes=episodes)
    return report


class _Empty(Exception):
    """A folder with nothing readable: its run is not made (rolled back)."""
