"""What a run reports, and to whom: the ``Tracker`` protocol, metric keys, episode records.

The trainer talks only to a ``Tracker``; sinks implement it (``rerun_sink.RerunSink`` writes the
run's ``recording.rrd``, ``JsonlSink`` the run folder's ``metrics.jsonl`` / ``episodes.jsonl``,
and the backend adds a database sink). ``FanOut`` sends every call to several sinks.
"""

from __future__ import annotations

import json
from dataclasses import Field, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol, get_type_hints

from .files import explaining, write_atomic

# Fixed, distinct colours (RGB) for the two fusion weights, so every plot of them reads the same
# way: the Rerun recording, the exported figures and the dashboard (frontend/src/charts.ts,
# checked against these by tests/test_results.py).
SERIES_COLOURS = {
    "fusion/beta_v": (230, 120, 20),  # vision: orange
    "fusion/beta_a": (40, 110, 220),  # audio: blue
}


def _split_metrics(split: str, what: str) -> dict[str, str]:
    return {
        f"{split}/spl": f"SPL of {what}",
        f"{split}/sr": f"success rate of {what}",
        f"{split}/sna": f"SNA of {what}",
        f"{split}/softspl": f"SoftSPL of {what}",
    }


# What the training process samples about itself and its machine (system_metrics.py).
SYSTEM_METRICS: dict[str, str] = {
    "system/cpu_percent": "CPU use of the training process, all its threads, in % of one core "
    "(0 to 100 x cores), averaged since the previous sample",
    "system/rss_mb": "resident memory of the training process, MiB",
    "system/threads": "threads of the training process",
    "system/load_1m": "the machine's 1-minute load average (runnable processes)",
    "system/disk_free_gb": "disk free under the run's folder, GiB",
    "system/spectra_disk_free_gb": "disk free under the spectrogram store ($AVNAV_CACHE), GiB",
    "system/sim_wait_share": "share (0 to 1) of the updates' wall time spent stepping the "
    "simulator (env.step), since the previous sample",
    "system/gpu0/util": "GPU 0's utilisation, % of time a kernel ran (system/gpu1/... for the "
    "next GPU the run uses; NVML, only on CUDA runs)",
    "system/gpu0/mem_mb": "GPU 0's memory in use (by every process on it), MiB",
    "system/gpu0/temp_c": "GPU 0's temperature, degrees Celsius",
}

# Every scalar key a run logs, with what it means: the one catalog the API serves
# (GET /api/metrics), so the dashboard's panels and tooltips, the sinks and the docs agree.
# tests/test_training.py checks that a run logs nothing outside it.
METRICS: dict[str, str] = {
    "train/return": "mean return of the training episodes that ended in the last updates",
    "train/success": "success rate of those episodes",
    "train/spl": "SPL of those episodes",
    "train/sna": "SNA of those episodes",
    "train/softspl": "SoftSPL of those episodes",
    "train/episodes": "training episodes finished so far",
    "loss/policy": "PPO's clipped surrogate loss",
    "loss/value": "value-function loss",
    "loss/entropy": "policy entropy (higher: more exploration)",
    "fusion/beta_v": "CRFN's learned weight of the visual stream",
    "fusion/beta_a": "CRFN's learned weight of the audio stream",
    "perf/fps": "training frames per second of the update",
    "perf/rollout_seconds": "seconds the update's rollout took",
    "perf/update_seconds": "seconds the update's PPO epochs took",
    "perf/eval_seconds": "seconds a val check took",
    "ppo/approx_kl": "approximate KL divergence of the policy update",
    "ppo/clip_fraction": "fraction of samples whose ratio was clipped",
    "ppo/explained_variance": "how much of the returns' variance the value function explains",
    "ppo/lr": "learning rate",
    "ppo/clip": "PPO clip range",
    **_split_metrics("val", "the val check (fixed val episodes)"),
    **_split_metrics("test", "the best val checkpoint on the test episodes"),
    "test/checkpoint": "update of the checkpoint the test evaluated",
    **_split_metrics("probe/audio", "the test episodes with audio blanked"),
    **_split_metrics("probe/visual", "the test episodes with vision blanked"),
    **SYSTEM_METRICS,
}
# Prefixes of the keys a resumed run does not reproduce: wall-clock times and the machine's
# state (everything else is bit-identical; docs/TRAINING.md, "Resume is exact").
WALL_CLOCK = ("perf/", "system/")
# The dashboard's first layouts: the run page's panels and the compare page's first curve.
RUN_PANELS = ("train/return", "train/success", "train/spl", "train/sna", "loss/policy",
              "loss/value", "loss/entropy", "perf/fps")  # fmt: skip
# val/spl first: the deterministic evaluation on fixed episodes is a paper's learning curve;
# train/spl (a running mean over whatever episodes training met) for runs without val checks.
COMPARE_KEYS = ("val/spl", "train/spl", "train/success", "train/return")

# Run states, in the words the backend's schema uses.
STATUSES = ("queued", "running", "finished", "failed", "cancelled")
# Where a run comes from: trained by a worker here, logged by a script through the client
# (``import avnav``), or imported from TensorBoard logs or a SoundSpaces run folder.
SOURCES = ("worker", "client", "tensorboard", "soundspaces")


def _text(max_length: int, description: str = "", **default) -> Any:
    """A text field of a record and the longest value its database column holds."""
    return field(metadata={"max_length": max_length, "description": description}, **default)


def _about(description: str, **default) -> Any:
    return field(metadata={"description": description}, **default)


@dataclass
class EpisodeRecord:
    """One evaluated (or sampled training) episode, with what a map or a table needs.

    The one declaration of an episode's fields: the database columns (backend/models.py), the
    store's field list, the API's ``EpisodeOut`` (and so the dashboard's generated types) and
    the record built from the env's final ``info`` (evaluate.episode_record) are derived from
    it. A new field needs this line, a migration (tests/test_migrations.py fails without one)
    and, to be seen, its display.
    """

    episode_id: str = _text(64)
    scene_id: str = _text(200)
    split: str = _text(8, "train, val or test")
    sounds: str = _text(16, "heard or unheard")
    sound: str = _text(200, "the goal's sound")
    success: float = _about("1 when the agent stopped within the goal radius")
    spl: float = _about("success weighted by shortest path length over the path walked")
    # Our simulator measures all of these; a run trained elsewhere (the client, a SoundSpaces
    # import) may not have them: null, never a made-up 0.
    sna: float | None = _about(
        "success weighted by the minimum number of actions over those taken", default=None
    )
    softspl: float | None = _about("SPL without the success factor (distance progress)",
                                   default=None)  # fmt: skip
    num_steps: int | None = _about("actions taken", default=None)
    num_action: int | None = _about("the fewest actions that reach the goal", default=None)
    geodesic_distance: float | None = _about(
        "shortest path length from the start, metres", default=None
    )
    distance_to_goal: float | None = _about(
        "geodesic distance left at the end, metres", default=None
    )
    trajectory: list[list[float]] = _about(
        "poses [x, y, rotation in degrees] per step", default_factory=list
    )
    shortest_path: list[list[float]] = _about(
        "positions [x, y] of a shortest path", default_factory=list
    )
    checkpoint_update: int | None = _about("update of the evaluated checkpoint", default=None)
    blank: str | None = _text(16, "modality blanked in a probe: audio or visual", default=None)
    blank_mode: str | None = _text(16, "probe: shuffle, mean or zero", default=None)
    draw: int = _about("evaluation draw (actions sampled with seed + draw)", default=0)
    collisions: int | None = _about(
        "moves into a wall or furniture (null: stored before collisions were recorded)",
        default=None,
    )
    # Observations per step, when asked for (the Rerun sink's frames); never stored in SQL.
    frames: list | None = field(default=None, repr=False, metadata={"stored": False})

    def to_dict(self, frames: bool = False) -> dict:
        d = asdict(self)
        if not frames:
            d.pop("frames")
        return d


def stored_fields() -> list[tuple[str, Any, Field]]:
    """(name, resolved type, dataclass field) of every field of an EpisodeRecord that the
    database and the API keep, in declaration order."""
    hints = get_type_hints(EpisodeRecord)
    return [
        (f.name, hints[f.name], f) for f in fields(EpisodeRecord) if f.metadata.get("stored", True)
    ]


EPISODE_FIELDS = tuple(name for name, _, _ in stored_fields())


class Tracker(Protocol):
    """The calls a training run makes; every sink implements all of them."""

    def log_scalars(self, update: int, env_steps: int, values: dict[str, float]) -> None: ...

    def log_episodes(
        self, update: int, env_steps: int, kind: str, episodes: list[EpisodeRecord]
    ) -> None:
        """``kind``: "eval" (fixed val/test episodes of a checkpoint) or "train" (a sample)."""

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None: ...

    def set_status(self, status: str, **info) -> None:
        """``status`` in STATUSES; ``info``: progress (0-1), fps, error, phase (what the run
        is doing) with, in an evaluation, episodes_done and episodes_total, ..."""

    def resume_from(self, update: int) -> None:
        """Forget everything logged after ``update`` (the checkpoint a resumed run starts from)."""

    def close(self) -> None: ...


def phase_text(
    phase: str, episodes_done: int | None = None, episodes_total: int | None = None
) -> str:
    """A phase as one line for people: "val check of update 200: 240 / 500 episodes"."""
    if episodes_done is None or episodes_total is None:
        return phase
    return f"{phase}: {episodes_done:,} / {episodes_total:,} episodes"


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
        with explaining(self.metrics_path, self.dir):
            self._metrics.write(json.dumps(line) + "\n")
            self._metrics.flush()

    def log_episodes(self, update: int, env_steps: int, kind: str, episodes) -> None:
        with explaining(self.episodes_path, self.dir):
            for e in episodes:
                line = {"update": update, "env_steps": env_steps, "kind": kind, **e.to_dict()}
                self._episodes.write(json.dumps(line) + "\n")
            self._episodes.flush()

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None:
        line = {"update": update, "env_steps": env_steps, "path": str(path), **metrics}
        log = self.dir / "checkpoints.jsonl"
        with explaining(log, self.dir), open(log, "a") as f:
            f.write(json.dumps(line) + "\n")

    def set_status(self, status: str, **info) -> None:
        write_atomic(self.dir / "status.json", json.dumps({"status": status, **info}), self.dir)

    def resume_from(self, update: int) -> None:
        self._metrics.close()
        self._episodes.close()
        for path in (self.metrics_path, self.episodes_path, self.dir / "checkpoints.jsonl"):
            kept = [line for line in read_jsonl(path) if line["update"] <= update]
            write_atomic(path, "".join(json.dumps(line) + "\n" for line in kept), self.dir)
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
