"""What a run reports, and to whom: the ``Tracker`` protocol, metric keys, episode records.

The trainer talks only to a ``Tracker``; sinks implement it (``rerun_sink.RerunSink`` writes the
run's ``recording.rrd``, ``JsonlSink`` the run folder's ``metrics.jsonl`` / ``episodes.jsonl``,
and the backend adds a database sink). ``FanOut`` sends every call to several sinks.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

# Every scalar key a run may log (the first block is what every run logs; the rest are PPO
# diagnostics). One place, so sinks, the API and the dashboard agree on names.
# Fixed, distinct colours (RGB) for the two fusion weights, so every plot of them reads the same
# way: the Rerun recording, the exported figures and the dashboard (frontend/src/charts.ts,
# checked against these by tests/test_results.py).
SERIES_COLOURS = {
    "fusion/beta_v": (230, 120, 20),  # vision: orange
    "fusion/beta_a": (40, 110, 220),  # audio: blue
}

METRIC_KEYS = (
    "train/return",
    "train/success",
    "train/spl",
    "train/sna",
    "loss/policy",
    "loss/value",
    "loss/entropy",
    "fusion/beta_v",
    "fusion/beta_a",
    "perf/fps",
    "perf/rollout_seconds",
    "perf/update_seconds",
    "val/spl",
    "val/sr",
    "val/sna",
    "val/softspl",
    "train/softspl",
    "train/episodes",
    "ppo/approx_kl",
    "ppo/clip_fraction",
    "ppo/explained_variance",
    "ppo/lr",
    "ppo/clip",
    "test/spl",
    "test/sr",
    "test/sna",
    "test/softspl",
    "test/checkpoint",
    "probe/audio/spl",
    "probe/audio/sr",
    "probe/audio/sna",
    "probe/audio/softspl",
    "probe/visual/spl",
    "probe/visual/sr",
    "probe/visual/sna",
    "probe/visual/softspl",
)

# Run states, in the words the backend's schema uses.
STATUSES = ("queued", "running", "finished", "failed", "cancelled")


@dataclass
class EpisodeRecord:
    """One evaluated (or sampled training) episode, with what a map or a table needs."""

    episode_id: str
    scene_id: str
    split: str
    sounds: str
    sound: str
    success: float
    spl: float
    sna: float
    softspl: float
    num_steps: int
    num_action: int
    geodesic_distance: float
    distance_to_goal: float
    trajectory: list  # [(x, y, rotation_degrees), ...]
    shortest_path: list  # [(x, y), ...]
    checkpoint_update: int | None = None
    blank: str | None = None  # modality blanked in a probe ("audio" / "visual")
    blank_mode: str | None = None  # what replaced it: "shuffle" / "mean" / "zero"
    draw: int = 0  # evaluation draw k (actions sampled with seed + k)
    frames: list | None = field(default=None, repr=False)  # observations per step, if recorded

    def to_dict(self, frames: bool = False) -> dict:
        d = asdict(self)
        if not frames:
            d.pop("frames")
        return d


class Tracker(Protocol):
    """The calls a training run makes; every sink implements all of them."""

    def log_scalars(self, update: int, env_steps: int, values: dict[str, float]) -> None: ...

    def log_episodes(
        self, update: int, env_steps: int, kind: str, episodes: list[EpisodeRecord]
    ) -> None:
        """``kind``: "eval" (fixed val/test episodes of a checkpoint) or "train" (a sample)."""

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None: ...

    def set_status(self, status: str, **info) -> None:
        """``status`` in STATUSES; ``info``: progress (0-1), fps, error, ..."""

    def resume_from(self, update: int) -> None:
        """Forget everything logged after ``update`` (the checkpoint a resumed run starts from)."""

    def close(self) -> None: ...


class FanOut:
    """A Tracker that forwards every call to each of ``sinks``."""

    def __init__(self, *sinks: Tracker):
        self.sinks = [s for s in sinks if s is not None]

    def __getattr__(self, name):
        def call(*args, **kwargs):
            for sink in self.sinks:
                getattr(sink, name)(*args, **kwargs)

        return call


class JsonlSink:
    """The run folder's own record: ``metrics.jsonl``, ``episodes.jsonl``, ``status.json``.

    Lines are flushed as they are written, so a killed process loses at most the line being
    written; ``resume_from`` rewrites both files without the lines after the checkpoint. This
    is what ``avnav train`` leaves behind without a database, and what rebuilds the Rerun
    recording of a resumed run.
    """

    def __init__(self, out_dir: str | Path):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.metrics_path = self.dir / "metrics.jsonl"
        self.episodes_path = self.dir / "episodes.jsonl"
        self._metrics = open(self.metrics_path, "a")
        self._episodes = open(self.episodes_path, "a")

    def log_scalars(self, update: int, env_steps: int, values: dict[str, float]) -> None:
        line = {
            "update": update,
            "env_steps": env_steps,
            **{k: float(v) for k, v in values.items()},
        }
        self._metrics.write(json.dumps(line) + "\n")
        self._metrics.flush()

    def log_episodes(self, update: int, env_steps: int, kind: str, episodes) -> None:
        for e in episodes:
            line = {"update": update, "env_steps": env_steps, "kind": kind, **e.to_dict()}
            self._episodes.write(json.dumps(line) + "\n")
        self._episodes.flush()

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None:
        line = {"update": update, "env_steps": env_steps, "path": str(path), **metrics}
        with open(self.dir / "checkpoints.jsonl", "a") as f:
            f.write(json.dumps(line) + "\n")

    def set_status(self, status: str, **info) -> None:
        tmp = self.dir / "status.json.tmp"
        tmp.write_text(json.dumps({"status": status, **info}))
        os.replace(tmp, self.dir / "status.json")

    def resume_from(self, update: int) -> None:
        self._metrics.close()
        self._episodes.close()
        for path in (self.metrics_path, self.episodes_path, self.dir / "checkpoints.jsonl"):
            kept = [line for line in read_jsonl(path) if line["update"] <= update]
            tmp = path.with_suffix(".tmp")
            tmp.write_text("".join(json.dumps(line) + "\n" for line in kept))
            os.replace(tmp, path)
        self._metrics = open(self.metrics_path, "a")
        self._episodes = open(self.episodes_path, "a")

    def close(self) -> None:
        self._metrics.close()
        self._episodes.close()


def read_jsonl(path: str | Path) -> list[dict]:
    """The complete lines of a JSONL file (a torn last line from a killed writer is skipped)."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
