"""A ``Tracker`` that writes the run's Rerun recording, ``<run folder>/recording.rrd``.

Entities (timelines ``update`` and ``env_steps`` throughout, plus ``episode_step`` for frames):

- ``/<key>`` for every scalar key (``/fusion/beta_v``, ``/val/spl``, ...): ``Scalars``.
- ``/eval/episodes/<episode_id>/map/{image,shortest,path,endpoints}``: the top-down map of a
  fixed evaluation episode, its path redrawn at every checkpoint; ``.../outcome``: a ``TextLog``.
  For the episodes that carry frames: ``.../depth``, ``.../rgb``,
  ``.../spectrogram/{left,right}`` and ``.../map/agent`` on ``episode_step``.
- ``/train/map/...``: the latest sampled training episode, one per update, so scrubbing the
  ``update`` timeline shows the agent improving.
- ``/checkpoints``, ``/status``: ``TextLog``.

Written with Rerun SDK 0.41. Read it back with ``rr.chunk.RrdReader``.
"""

from __future__ import annotations

import time
import uuid
from functools import lru_cache
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .sim import GOAL, SHORTEST_PATH, START, MapFrame, path_colours, resolve_dataset, scene_image
from .tracking import EPISODE_FIELDS, SERIES_COLOURS, EpisodeRecord, read_jsonl

SERIES_STYLE = {key: (key.rsplit("/", 1)[-1], rgb) for key, rgb in SERIES_COLOURS.items()}
MAP_METERS_PER_PIXEL = 0.05
MAP_MAX_PIXELS = 512  # longer side; big scenes get a coarser map rather than a huge image
FLUSH_SECONDS = 2.0  # the most a killed process loses


@lru_cache(maxsize=32)
def _scene_map(dataset: str, scene_id: str) -> tuple[np.ndarray, MapFrame]:
    """The map image of a scene (no path) and its pixel frame, drawn once per scene."""
    scene = resolve_dataset(dataset).scene(scene_id)
    x0, y0, x1, y1 = scene.bounds
    mpp = max(MAP_METERS_PER_PIXEL, max(x1 - x0, y1 - y0) / MAP_MAX_PIXELS)
    image, frame = scene_image(scene, mpp)
    return np.asarray(image), frame


def _xy(trajectory: list) -> np.ndarray:
    """(T, 2) positions of a trajectory of (x, y[, heading]) rows."""
    return np.asarray(trajectory, dtype=np.float64).reshape(len(trajectory), -1)[:, :2]


def _path_segments(frame: MapFrame, trajectory: list) -> np.ndarray:
    """The agent's path in pixels as (n, 2, 2) segments, repeats (turns, collisions) dropped
    so the dark -> light colour ramp follows the distance walked (as ``top_down_map`` does)."""
    xy = _xy(trajectory)
    if len(xy) == 0:
        return np.zeros((0, 2, 2))
    keep = np.ones(len(xy), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(xy, axis=0)) > 1e-9, axis=1)
    px = frame.to_pixel(xy[keep])
    return np.stack([px[:-1], px[1:]], axis=1)


def _outcome(ep: EpisodeRecord) -> str:
    return f"SPL {ep.spl:.2f} SR {ep.success:.0f} SNA {ep.sna:.2f}"


def _blueprint(focus: tuple[str, bool] | None) -> rrb.Blueprint:
    """Beta curves and the eval map first; ``focus`` = (episode entity, has frames) once known."""
    ep = focus[0] if focus else None
    rows: list[rrb.Container] = [
        rrb.Horizontal(
            rrb.TimeSeriesView(origin="/fusion", name="fusion weights (beta_v, beta_a)"),
            rrb.Spatial2DView(origin=f"{ep}/map" if ep else "/eval/episodes", name="eval map"),
            rrb.Spatial2DView(origin="/train/map", name="latest training episode"),
        )
    ]
    if focus and focus[1]:
        rows.append(
            rrb.Horizontal(
                rrb.Spatial2DView(origin=f"{ep}/depth", name="depth"),
                rrb.Spatial2DView(origin=f"{ep}/rgb", name="rgb"),
                rrb.Spatial2DView(origin=f"{ep}/spectrogram/left", name="left ear"),
                rrb.Spatial2DView(origin=f"{ep}/spectrogram/right", name="right ear"),
            )
        )
    rows.append(
        rrb.Horizontal(
            rrb.TimeSeriesView(origin="/val", name="val"),
            rrb.TimeSeriesView(origin="/train", name="train"),
            rrb.TimeSeriesView(origin="/loss", name="loss"),
            rrb.Tabs(rrb.TimeSeriesView(origin="/ppo"), rrb.TimeSeriesView(origin="/perf")),
        )
    )
    rows.append(
        rrb.Horizontal(
            rrb.TextLogView(origin="/checkpoints", name="checkpoints"),
            rrb.TextLogView(origin="/status", name="status"),
        )
    )
    return rrb.Blueprint(rrb.Vertical(*rows), rrb.TimePanel(timeline="update"))


class RerunSink:
    """Writes ``<out_dir>/recording.rrd``; implements ``tracking.Tracker``.

    Creating one starts a new file (replacing an old one); a resumed run then calls
    ``resume_from`` to put back what the run folder kept. ``dataset`` names the dataset whose
    scenes the episodes' ``scene_id`` refer to (for the maps).
    """

    def __init__(
        self,
        out_dir: str | Path,
        dataset: str,
        run_name: str = "run",
        recording_id: str | None = None,
        max_eval_maps: int = 8,
        max_frame_episodes: int = 2,
    ):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / "recording.rrd"
        self.dataset = dataset
        self.run_name = run_name
        # A resumed run (a new process) must write the same recording: derive the default id
        # from the run folder rather than drawing a random one.
        default_id = uuid.uuid5(uuid.NAMESPACE_URL, str(self.dir.resolve()))
        self.recording_id = recording_id or str(default_id)
        self.max_eval_maps = max_eval_maps
        self.max_frame_episodes = max_frame_episodes
        self._rec: rr.RecordingStream | None = None
        self._flushed = 0.0
        self._start()

    # -- stream ---------------------------------------------------------------------------

    def _start(self) -> None:
        """A fresh recording.rrd (same recording id), replacing whatever file was there."""
        if self._rec is not None:
            self._rec.disconnect()  # writes the old stream's footer before the file is replaced
        rec = rr.RecordingStream("avnav", recording_id=self.recording_id)
        # Wall-clock time would exist only for live rows, not for those rebuilt on resume.
        rec.set_log_time_enabled(False)
        rec.save(self.path)
        rec.send_recording_name(self.run_name)
        self._rec = rec
        self._named: set[str] = set()  # entities whose static SeriesLines were logged
        self._eval_maps: set[str] = set()  # eval episodes whose map image was logged
        self._train_scene: str | None = None  # scene of the map image under /train/map
        self._focus: tuple[str, bool] | None = None
        self._rebuilding = False
        rec.send_blueprint(_blueprint(None))

    def _at(self, update: int, env_steps: int) -> None:
        self._rec.set_time("update", sequence=int(update))
        self._rec.set_time("env_steps", sequence=int(env_steps))

    def _flush(self) -> None:
        # At most every FLUSH_SECONDS: a killed run loses at most that much, and the file is not
        # split into one small chunk per entity and call (~1 KB each, 13x the size).
        now = time.monotonic()
        if not self._rebuilding and now - self._flushed >= FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        """Write everything logged so far to the file."""
        self._rec.flush()
        self._flushed = time.monotonic()

    def _name_series(self, key: str) -> None:
        if key in self._named:
            return
        self._named.add(key)
        name, colour = SERIES_STYLE.get(key, (key.rsplit("/", 1)[-1], None))
        self._rec.log(f"/{key}", rr.SeriesLines(names=name, colors=colour), static=True)

    def _focus_on(self, entity: str, frames: bool) -> None:
        """Point the blueprint's map (and frame views) at the first eval episode seen."""
        if self._focus is None or (frames and not self._focus[1]):
            self._focus = (entity, frames)
            self._rec.send_blueprint(_blueprint(self._focus))

    # -- Tracker ----------------------------------------------------------------------------

    def log_scalars(self, update: int, env_steps: int, values: dict[str, float]) -> None:
        self._at(update, env_steps)
        for key, value in values.items():
            self._name_series(key)
            self._rec.log(f"/{key}", rr.Scalars(float(value)))
        self._flush()

    def log_episodes(
        self, update: int, env_steps: int, kind: str, episodes: list[EpisodeRecord]
    ) -> None:
        if not episodes:
            return
        self._at(update, env_steps)
        if kind == "eval":
            framed = [ep for ep in episodes if ep.frames][: self.max_frame_episodes]
            # A framed episode past the map quota still gets its map: its agent walks on it.
            mapped = episodes[: self.max_eval_maps]
            ids = {id(ep) for ep in mapped}
            for ep in mapped + [ep for ep in framed if id(ep) not in ids]:
                self._log_eval_map(ep)
            for ep in framed:
                self._log_frames(ep)
        elif kind == "train":
            self._log_train_map(episodes[-1])
        self._flush()

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None:
        self._at(update, env_steps)
        summary = " ".join(f"{k} {v:.3g}" for k, v in metrics.items() if isinstance(v, float | int))
        self._rec.log("/checkpoints", rr.TextLog(f"update {update}: {path}  {summary}".rstrip()))
        self._flush()

    def set_status(self, status: str, **info) -> None:
        level = {"failed": "ERROR", "cancelled": "WARN"}.get(status, "INFO")
        text = " ".join([status, *(f"{k}={v}" for k, v in info.items())])
        self._rec.log("/status", rr.TextLog(text, level=level))
        self._flush()

    def resume_from(self, update: int) -> None:
        """Rebuild recording.rrd from the run folder's JSONL files (kept lines: ``<= update``).

        An .rrd cannot be truncated in place, and a SIGKILLed writer leaves a torn file without
        its footer, so the old file is never read: a fresh one replaces it. ``JsonlSink`` runs
        first and has already cut its files at ``update``. The JSONL holds no observation
        frames, so rebuilt eval episodes have their maps and paths but no depth/rgb/audio.
        """
        self._start()
        self._rebuilding = True
        metrics = [m for m in read_jsonl(self.dir / "metrics.jsonl") if m["update"] <= update]
        self._send_scalar_columns(metrics)
        groups: dict[tuple[int, int, str], list[EpisodeRecord]] = {}
        for line in read_jsonl(self.dir / "episodes.jsonl"):
            if line["update"] <= update:
                ep = EpisodeRecord(**{k: v for k, v in line.items() if k in EPISODE_FIELDS})
                groups.setdefault((line["update"], line["env_steps"], line["kind"]), []).append(ep)
        for (u, steps, kind), eps in groups.items():
            self.log_episodes(u, steps, kind, eps)
        for line in read_jsonl(self.dir / "checkpoints.jsonl"):
            if line["update"] <= update:
                rest = {k: v for k, v in line.items() if k not in ("update", "env_steps", "path")}
                self.log_checkpoint(line["update"], line["env_steps"], line["path"], rest)
        self._rebuilding = False
        self._rec.flush()

    def close(self) -> None:
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()  # finishes the file: footer with the chunk manifest
            self._rec = None

    # -- helpers ----------------------------------------------------------------------------

    def _send_scalar_columns(self, lines: list[dict]) -> None:
        """Every scalar of ``lines`` (metrics.jsonl rows), one ``send_columns`` per key."""
        series: dict[str, tuple[list[int], list[int], list[float]]] = {}
        for line in lines:
            for key, value in line.items():
                if key not in ("update", "env_steps"):
                    u, s, v = series.setdefault(key, ([], [], []))
                    u.append(line["update"])
                    s.append(line["env_steps"])
                    v.append(value)
        for key, (u, s, v) in series.items():
            self._name_series(key)
            self._rec.send_columns(
                f"/{key}",
                indexes=[
                    rr.TimeColumn("update", sequence=u),
                    rr.TimeColumn("env_steps", sequence=s),
                ],
                columns=rr.Scalars.columns(scalars=np.asarray(v, dtype=np.float64)),
            )

    def _log_map(self, base: str, ep: EpisodeRecord, image: bool, route: bool) -> None:
        """``ep``'s path under ``base``; with ``image`` the scene's map, with ``route`` the
        shortest path and the start and goal."""
        picture, frame = _scene_map(self.dataset, ep.scene_id)
        width = max(1.0, 0.04 / frame.mpp)
        if image:
            self._rec.log(f"{base}/image", rr.Image(picture))
        if route:
            best = np.asarray(ep.shortest_path, dtype=np.float64).reshape(-1, 2)
            self._rec.log(
                f"{base}/shortest",
                rr.LineStrips2D(
                    [frame.to_pixel(best)], colors=SHORTEST_PATH, radii=2 * width, draw_order=20
                ),
            )
            ends = [  # start blue, goal red, as habitat draws them
                (xy, colour, label)
                for xy, colour, label in (
                    (ep.trajectory[0][:2] if ep.trajectory else None, START, "start"),
                    (best[-1] if len(best) else None, GOAL, "goal"),
                )
                if xy is not None
            ]
            self._rec.log(
                f"{base}/endpoints",
                rr.Points2D(
                    frame.to_pixel(np.array([e[0] for e in ends]).reshape(-1, 2)),
                    colors=[e[1] for e in ends],
                    radii=max(3.0, 0.15 / frame.mpp),
                    labels=[e[2] for e in ends],
                    draw_order=40,
                ),
            )
        segments = _path_segments(frame, ep.trajectory)
        # An empty batch (the agent never moved) clears the previous checkpoint's path.
        self._rec.log(
            f"{base}/path",
            rr.LineStrips2D(
                segments,
                colors=path_colours(len(segments)),
                radii=width,
                labels=_outcome(ep),
                show_labels=False,
                draw_order=30,
            ),
        )

    def _log_eval_map(self, ep: EpisodeRecord) -> None:
        base = f"/eval/episodes/{rr.escape_entity_path_part(ep.episode_id)}"
        # Eval episodes are fixed: their scene, shortest path and endpoints are drawn once.
        first = base not in self._eval_maps
        self._log_map(f"{base}/map", ep, image=first, route=first)
        self._eval_maps.add(base)
        self._rec.log(f"{base}/outcome", rr.TextLog(_outcome(ep)))
        self._focus_on(base, False)

    def _log_train_map(self, ep: EpisodeRecord) -> None:
        # The image is logged only when the scene changes: latest-at keeps showing it, and a
        # map per update would dominate the file.
        self._log_map("/train/map", ep, image=ep.scene_id != self._train_scene, route=True)
        self._train_scene = ep.scene_id
        text = f"{ep.episode_id} ({ep.scene_id}, {ep.sound}): {_outcome(ep)}"
        self._rec.log("/train/map/outcome", rr.TextLog(text))

    def _log_frames(self, ep: EpisodeRecord) -> None:
        base = f"/eval/episodes/{rr.escape_entity_path_part(ep.episode_id)}"
        _, frame = _scene_map(self.dataset, ep.scene_id)
        positions = frame.to_pixel(_xy(ep.trajectory))
        spectra = [f["spectrogram"] for f in ep.frames if "spectrogram" in f]
        # One scale for the whole episode so loudness changes show between steps.
        top = max((float(np.max(s)) for s in spectra), default=0.0) or 1.0
        for k, obs in enumerate(ep.frames):
            self._rec.set_time("episode_step", sequence=k)
            if "depth" in obs:
                # Stored as metres/10 in [0, 1]: 0.1 stored units is one metre. float16 is the
                # precision the dataset keeps anyway (datasets.quantize_depth), at half the bytes.
                depth = np.asarray(obs["depth"], dtype=np.float16)
                self._rec.log(f"{base}/depth", rr.DepthImage(depth, meter=0.1))
            if "rgb" in obs:
                self._rec.log(f"{base}/rgb", rr.Image(np.asarray(obs["rgb"], dtype=np.uint8)))
            if "spectrogram" in obs:
                spec = np.asarray(obs["spectrogram"], dtype=np.float32)[::-1]  # low freqs down
                grey = np.rint(np.clip(spec / top, 0.0, 1.0) * 255).astype(np.uint8)
                for ear, channel in (("left", 0), ("right", 1)):
                    self._rec.log(f"{base}/spectrogram/{ear}", rr.Image(grey[..., channel]))
            if len(positions):
                p = positions[min(k, len(positions) - 1)]
                self._rec.log(
                    f"{base}/map/agent",
                    rr.Points2D([p], colors=START, radii=max(3.0, 0.12 / frame.mpp), draw_order=50),
                )
        # Later logs (maps, text) belong to the checkpoint, not to a step of this episode.
        self._rec.disable_timeline("episode_step")
        self._focus_on(base, True)
