"""Episode videos: what the agent saw (depth or RGB), the top-down map with its path so far and
a title line, one step per 1/steps_per_second s, with the binaural audio it heard; side by side
with another run's walk of the same episode (the run page's "compare with baseline").

An MP4 (H.264 yuv420p + stereo AAC, the index first: "+faststart", so that a browser plays it
while it loads; QuickTime and PowerPoint play it too), or a silent animated GIF / WebP for
slides and READMEs. PyAV (FFmpeg's libraries, libx264 and FFmpeg's AAC encoder in its wheels)
encodes; nothing here writes a container by hand.

Nothing is stored per step: the frames and sounds are re-created by the simulator at the
recorded poses by the same functions as the episode view's frame.png and audio.wav
(``backend.frames``), and the map is ``trainer.sim.top_down_map`` of the paper figures.

A step's sound: audio.wav of step t is 1 s (the clip the agent's spectrogram is computed
from). In the video a step lasts 1/steps_per_second s and plays the first that long of its
clip: step t spans samples round(t * fs / sps) to round((t + 1) * fs / sps) of the track, so at
1 step per second the track is the steps' WAVs one after the other. Side by side, the MP4
plays one walk's sound (``heard``: the run's, or the baseline's), and that panel's title starts
with a note sign: two binaural tracks mixed would place neither source.
"""

from __future__ import annotations

import functools
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .frames import VIEWS, episode_pcm, view_image

MAX_STEPS_PER_SECOND = 30
MAX_STEPS = 1000  # twice the simulator's episode limit: a bound on one export's CPU time
# One panel: a title line over the view and the map, two squares; side by side, two panels
# (1280 x 360). Even sizes: yuv420p halves both.
VIEW_SIZE = 320
TITLE_HEIGHT = 40
PANEL_WIDTH = 2 * VIEW_SIZE
PANEL_HEIGHT = TITLE_HEIGHT + VIEW_SIZE
AGENT = (255, 176, 0)  # the agent at this step, as the dashboard's map marks it (#ffb000)
AUDIO_BIT_RATE = 128_000
FORMATS = ("mp4", "gif", "webp")
MEDIA_TYPES = {"mp4": "video/mp4", "gif": "image/gif", "webp": "image/webp"}
# Two exports at once at most: each holds a core (and a frame of each side) busy for seconds.
_exports = threading.BoundedSemaphore(2)


class NotFound(ValueError):
    """A run or episode that is not there (the API's 404)."""


class BadRequest(ValueError):
    """Choices that do not go together (the API's 422)."""


class CannotRender(ValueError):
    """An episode that is there but cannot be made into a video (the API's 409)."""


@dataclass(frozen=True)
class Walk:
    """One run's walk of an episode: what a panel of the video shows."""

    label: str  # the method, as the compare page names runs
    dataset: str
    split: str
    sounds: str
    episode_id: str
    scene_id: str
    spl: float
    trajectory: tuple  # (x, y, heading in degrees) per step
    shortest_path: tuple  # (x, y) from the start to the goal

    @property
    def steps(self) -> int:
        return len(self.trajectory)


def walks(store, run_id: int, row_id: int, baseline: int | None = None) -> list[Walk]:
    """The episode row ``row_id`` of run ``run_id`` and, with ``baseline``, that run's walk of
    the same episode (same id, split and sounds, as "compare with baseline" finds it)."""
    from .aggregate import groups
    from .queries import episode, same_episode

    run = store.get_run(run_id)
    if run is None:
        raise NotFound(f"run {run_id} does not exist")
    ep = episode(store, run_id, row_id)
    if ep is None:
        raise NotFound(f"run {run_id} has no episode row {row_id}")
    runs = [run]
    if baseline is not None:
        other = store.get_run(baseline)
        if other is None:
            raise NotFound(f"baseline: run {baseline} does not exist")
        if baseline == run_id:
            raise CannotRender("baseline: choose another run than the episode's own")
        if other.dataset != run.dataset:
            raise CannotRender(
                f"baseline: run {baseline} is on {other.dataset}, run {run_id} on {run.dataset}:"
                " the same episode id is another episode there"
            )
        runs.append(other)
    for r in runs:
        if r.source != "worker":
            raise CannotRender(
                f"run {r.id} was trained elsewhere: its frames and sounds cannot be re-created"
            )
    eps = [ep]
    if baseline is not None:
        if ep.kind != "eval" or ep.split not in ("val", "test"):
            raise CannotRender(
                f"only val and test episodes can be compared (row {row_id} is {ep.kind}/{ep.split})"
            )
        found = same_episode(store, [baseline], ep.episode_id, ep.split, ep.sounds)[baseline]
        if found is None:
            raise CannotRender(
                f"baseline: run {baseline} has not evaluated episode {ep.episode_id} on "
                f"{ep.split}/{ep.sounds}"
            )
        eps.append(found)
    labels = {r.id: g.label for g in groups(runs) for r in g.runs}
    out = []
    for r, e in zip(runs, eps, strict=True):
        if e.kind != "eval":  # sampled training episodes are not in a fixed set
            raise CannotRender(f"episode row {e.id} is a sampled training episode: not re-created")
        if not e.trajectory:
            raise CannotRender(f"run {r.id} logged no trajectory for episode {e.episode_id}")
        if len(e.trajectory) > MAX_STEPS:
            raise CannotRender(
                f"episode row {e.id} has {len(e.trajectory)} steps: at most {MAX_STEPS}"
            )
        out.append(
            Walk(
                label=f"{labels[r.id]} #{r.id}", dataset=r.dataset, split=e.split,
                sounds=e.sounds, episode_id=e.episode_id, scene_id=e.scene_id,
                spl=float(e.spl), trajectory=tuple(tuple(p) for p in e.trajectory),
                shortest_path=tuple(tuple(p) for p in e.shortest_path or ()),
            )
        )  # fmt: skip
    return out


def _check(steps_per_second: int, view: str) -> None:
    if isinstance(steps_per_second, bool) or not isinstance(steps_per_second, int):
        raise ValueError(f"steps_per_second={steps_per_second!r}: a whole number")
    if not 1 <= steps_per_second <= MAX_STEPS_PER_SECOND:
        raise ValueError(f"steps_per_second={steps_per_second}: 1 to {MAX_STEPS_PER_SECOND}")
    if view not in VIEWS:
        raise ValueError(f"view={view!r} is not one of {VIEWS}")


# ---- frames ---------------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)  # the title's and the step's sizes: loaded once each
def _font(size: int) -> ImageFont.FreeTypeFont:
    from matplotlib import font_manager  # ships DejaVu Sans: the same text on every machine

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)


def _fit(draw: ImageDraw.ImageDraw, text: str, font, width: float) -> str:
    """``text``, cut with an ellipsis to ``width`` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "…", font=font) > width:
        text = text[:-1]
    return text + "…"


class _MapMaker:
    """A walk's top-down map at each step: the scene and its path so far, the agent marked."""

    def __init__(self, walk: Walk):
        from trainer.sim import MapFrame, resolve_dataset

        try:
            self.scene = resolve_dataset(walk.dataset).scene(walk.scene_id)
        except (KeyError, ValueError, OSError) as exc:
            raise CannotRender(f"scene {walk.scene_id!r} of {walk.dataset}: {exc}") from None
        x0, y0, x1, y1 = self.scene.bounds
        self.mpp = max(x1 - x0, y1 - y0) / (VIEW_SIZE - 8)  # the longer side fits the square
        self.frame = MapFrame(self.scene, self.mpp)
        self.walk = walk
        self.best = np.array(walk.shortest_path, dtype=float).reshape(-1, 2)

    def at(self, t: int) -> Image.Image:
        from trainer.sim import top_down_map

        path = np.array(self.walk.trajectory[: t + 1], dtype=float)
        img = Image.fromarray(top_down_map(self.scene, path, self.best, meters_per_pixel=self.mpp))
        draw = ImageDraw.Draw(img)
        x, y = self.frame.to_pixel(path[-1, :2])[0]
        r = max(4.0, 0.2 / self.mpp)
        draw.ellipse([x - r, y - r, x + r, y + r], fill=AGENT, outline=(0, 0, 0))
        return img


def _panel(walk: Walk, maps: _MapMaker, t: int, view: str, heard: bool = False) -> Image.Image:
    """Step ``t`` of a walk (its last step held once it has ended); ``heard``: the video plays
    this walk's sound (a note sign before the title)."""
    held = t >= walk.steps
    t = min(t, walk.steps - 1)
    out = Image.new("RGB", (PANEL_WIDTH, PANEL_HEIGHT), "white")
    seen = view_image(
        walk.dataset, walk.split, walk.sounds, walk.episode_id, walk.trajectory[t], view
    )
    out.paste(seen.convert("RGB").resize((VIEW_SIZE, VIEW_SIZE), Image.BILINEAR), (0, TITLE_HEIGHT))
    m = maps.at(t)
    out.paste(
        m, (VIEW_SIZE + (VIEW_SIZE - m.width) // 2, TITLE_HEIGHT + (VIEW_SIZE - m.height) // 2)
    )
    draw = ImageDraw.Draw(out)
    big, small = _font(17), _font(13)
    step = f"step {t} / {walk.steps - 1}" + (" (ended)" if held else "")
    step_w = draw.textlength(step, font=small)
    title = (
        "\u266a " if heard else ""
    ) + f"{walk.label} · episode {walk.episode_id} · SPL {walk.spl:.2f}"
    draw.text((10, 10), _fit(draw, title, big, PANEL_WIDTH - step_w - 30), fill="black", font=big)
    draw.text((PANEL_WIDTH - 10 - step_w, 13), step, fill=(90, 90, 90), font=small)
    return out


def frames(ws: list[Walk], view: str = "depth", heard: int | None = None) -> Iterator[np.ndarray]:
    """The video's frames, one per step of the longest walk: the walks' panels side by side
    (RGB uint8, PANEL_HEIGHT x PANEL_WIDTH * len(ws)); a walk that has ended holds its last.
    ``heard``: the walk whose sound plays, marked when there are several."""
    maps = [_MapMaker(w) for w in ws]
    for t in range(max(w.steps for w in ws)):
        row = Image.new("RGB", (PANEL_WIDTH * len(ws), PANEL_HEIGHT), "white")
        for i, (w, m) in enumerate(zip(ws, maps, strict=True)):
            marked = heard == i and len(ws) > 1
            row.paste(_panel(w, m, t, view, marked), (i * PANEL_WIDTH, 0))
            if i:  # a rule between the runs
                ImageDraw.Draw(row).line([(i * PANEL_WIDTH, 0), (i * PANEL_WIDTH, PANEL_HEIGHT)],
                                         fill=(120, 120, 120), width=2)  # fmt: skip
        yield np.asarray(row)


# ---- sound ----------------------------------------------------------------------------------


def step_bounds(steps: int, fs: int, steps_per_second: int) -> np.ndarray:
    """Where each step's sound starts in the track, and where the last ends (steps + 1)."""
    return np.round(np.arange(steps + 1) * fs / steps_per_second).astype(np.int64)


def soundtrack(walk: Walk, steps: int, steps_per_second: int) -> tuple[Iterator[np.ndarray], int]:
    """The track of ``steps`` steps (the walk's, then silence), one int16 (2, n) block per
    step: the start of each step's clip (see the module's note), and the sample rate."""
    _, fs = episode_pcm(walk.dataset, walk.split, walk.sounds, walk.episode_id, walk.trajectory[0])
    bounds = step_bounds(steps, fs, steps_per_second)

    def blocks() -> Iterator[np.ndarray]:
        for t in range(steps):
            n = int(bounds[t + 1] - bounds[t])
            if t >= walk.steps:
                yield np.zeros((2, n), dtype="<i2")
                continue
            pcm, _ = episode_pcm(
                walk.dataset, walk.split, walk.sounds, walk.episode_id, walk.trajectory[t]
            )
            yield pcm[:, :n]

    return blocks(), fs


# ---- encoding -------------------------------------------------------------------------------


Progress = Callable[[int, int], None]  # (steps done, steps in all)


def render(
    ws: list[Walk],
    fmt: str = "mp4",
    view: str = "depth",
    steps_per_second: int = 4,
    progress: Progress | None = None,
    heard: int = 0,
) -> bytes:
    """The video of walks ``ws`` as ``fmt`` ("mp4", "gif", "webp"); an MP4 plays the sound of
    walk ``heard`` (0: the run's, 1: the baseline's beside it)."""
    _check(steps_per_second, view)
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r} is not one of {FORMATS}")
    if not ws:
        raise ValueError("no walk to show")
    if not 0 <= heard < len(ws):
        raise BadRequest("audio=baseline needs a baseline (baseline=RUN): whose walk to hear")
    with _exports:
        if fmt == "mp4":
            return _mp4(ws, view, steps_per_second, progress, heard)
        return _animation(ws, fmt, view, steps_per_second, progress)


def _mp4(ws: list[Walk], view: str, sps: int, progress: Progress | None, heard: int) -> bytes:
    import av

    steps = max(w.steps for w in ws)
    sound, fs = soundtrack(ws[heard], steps, sps)
    with tempfile.TemporaryDirectory(prefix="avnav-video-") as tmp:
        # A file, not a buffer: +faststart moves the index to the front in a second pass.
        path = Path(tmp) / "episode.mp4"
        with av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"}) as out:
            video = out.add_stream("libx264", rate=sps)
            video.width, video.height = PANEL_WIDTH * len(ws), PANEL_HEIGHT
            video.pix_fmt = "yuv420p"  # what browsers, QuickTime and PowerPoint decode
            # veryfast: about half the CPU of the default for a few % more bytes at this size.
            video.options = {"crf": "20", "preset": "veryfast"}
            audio = out.add_stream("aac", rate=fs, layout="stereo")
            audio.bit_rate = AUDIO_BIT_RATE
            audio.options = {"aac_coder": "fast"}  # 1/7 of twoloop's time; AAC-LC still
            start = 0
            for t, (image, pcm) in enumerate(zip(frames(ws, view, heard), sound, strict=True)):
                frame = av.VideoFrame.from_ndarray(image, format="rgb24")
                frame.pts = t
                out.mux(video.encode(frame))
                block = av.AudioFrame.from_ndarray(
                    np.ascontiguousarray(pcm.T).reshape(1, -1), format="s16", layout="stereo"
                )  # packed: the ears interleaved, as in the WAV
                block.sample_rate, block.pts = fs, start
                start += pcm.shape[1]
                out.mux(audio.encode(block))
                if progress:
                    progress(t + 1, steps)
            out.mux(video.encode(None))
            out.mux(audio.encode(None))
        return path.read_bytes()


def _animation(ws: list[Walk], fmt: str, view: str, sps: int, progress: Progress | None) -> bytes:
    import io

    steps = max(w.steps for w in ws)
    images = []
    for t, image in enumerate(frames(ws, view)):
        # GIF: 256 colours, one adaptive palette per frame (the maps and views have few).
        img = Image.fromarray(image)
        images.append(
            img.quantize(colors=255, method=Image.Quantize.MEDIANCUT) if fmt == "gif" else img
        )
        if progress:
            progress(t + 1, steps)
    buf = io.BytesIO()
    opts = {"lossless": False, "quality": 80, "method": 4} if fmt == "webp" else {"optimize": False}
    images[0].save(
        buf, format=fmt.upper(), save_all=True, append_images=images[1:],
        duration=round(1000 / sps), loop=0, **opts,
    )  # fmt: skip
    return buf.getvalue()


def filename(ws: list[Walk], run_id: int, fmt: str, baseline: int | None = None) -> str:
    """``run12-episode17.mp4``, ``run12-vs-run9-episode17.mp4``."""
    side = f"-vs-run{baseline}" if baseline is not None else ""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in ws[0].episode_id)
    return f"run{run_id}{side}-episode{safe}.{fmt}"
