"""What the agent saw and heard at one step of a recorded episode: a PNG, and a WAV.

The simulator re-creates the observation at the recorded pose (views and spectrograms are
deterministic and cached), so nothing per step has to be stored in the database.
"""

from __future__ import annotations

import functools
import io
import threading
import wave

import numpy as np
from matplotlib import colormaps
from PIL import Image

SCALE = 2  # pixels per observation pixel
# One gain for every step (not a per-clip normalisation), so that a step nearer the goal
# sounds louder, as the agent hears it; the rare peak above full scale is clipped.
AUDIO_GAIN = 0.5


VIEWS = ("depth", "rgb")  # what an agent can see, as the episode views and videos show it


@functools.lru_cache(maxsize=8)
def _core(dataset: str, split: str, sounds: str, visual: str = "depth"):
    from trainer.sim import AudioGoalCore

    return AudioGoalCore(dataset, split, sounds, visual=visual, audio=True), threading.Lock()


def _depth_image(depth: np.ndarray) -> Image.Image:
    d = np.clip(depth[..., 0], 0.0, 1.0)
    grey = (d / max(float(d.max()), 1e-6) * 255).astype(np.uint8)  # brighter = farther
    return Image.fromarray(grey).resize((grey.shape[1] * SCALE, grey.shape[0] * SCALE))


def _spectrogram_image(spec: np.ndarray, height: int) -> Image.Image:
    """Left and right ear side by side, low frequencies at the bottom, shared colour scale."""
    top = max(float(spec.max()), 1e-6)
    ears = [colormaps["viridis"](spec[::-1, :, ear] / top)[..., :3] for ear in (0, 1)]
    gap = np.ones((spec.shape[0], 2, 3))
    rgb = (np.concatenate([ears[0], gap, ears[1]], axis=1) * 255).astype(np.uint8)
    width = int(rgb.shape[1] * height / rgb.shape[0])
    return Image.fromarray(rgb).resize((width, height), Image.NEAREST)


def _rgb_image(rgb: np.ndarray) -> Image.Image:
    return Image.fromarray(rgb).resize((rgb.shape[1] * SCALE, rgb.shape[0] * SCALE))


def view_image(
    dataset: str, split: str, sounds: str, episode_id: str, pose, view: str = "depth"
) -> Image.Image:
    """What ``episode_id``'s agent sees at ``pose``, as the episode view shows it (``view`` is
    "depth", brighter = farther, or "rgb"), ``SCALE`` times the observation's size."""
    if view not in VIEWS:
        raise ValueError(f"view={view!r} is not one of {VIEWS}")
    core, lock = _core(dataset, split, sounds, view)
    with lock:
        obs = core.observation_at(episode_id, float(pose[0]), float(pose[1]), float(pose[2]))
    return _depth_image(obs["depth"]) if view == "depth" else _rgb_image(obs["rgb"])


def frame_png(dataset: str, split: str, sounds: str, episode_id: str, pose) -> bytes:
    """Depth frame and binaural spectrogram of ``episode_id`` at ``pose`` = (x, y, heading)."""
    core, lock = _core(dataset, split, sounds, "depth")
    with lock:
        obs = core.observation_at(episode_id, float(pose[0]), float(pose[1]), float(pose[2]))
    depth = _depth_image(obs["depth"])
    spec = _spectrogram_image(obs["spectrogram"], depth.height)
    out = Image.new("RGB", (depth.width + 8 + spec.width, depth.height), "white")
    out.paste(depth.convert("RGB"), (0, 0))
    out.paste(spec, (depth.width + 8, 0))
    buf = io.BytesIO()
    out.save(buf, format="PNG")
    return buf.getvalue()


def episode_pcm(
    dataset: str, split: str, sounds: str, episode_id: str, pose
) -> tuple[np.ndarray, int]:
    """The 1 s of binaural audio ``episode_id``'s agent hears at ``pose`` = (x, y, heading),
    what its spectrogram shows: 16-bit samples (2 ears, left first; fs of them) and fs."""
    core, lock = _core(dataset, split, sounds, "depth")
    with lock:
        audio = core.audio_at(episode_id, float(pose[0]), float(pose[1]), float(pose[2]))
    return np.round(np.clip(audio * AUDIO_GAIN, -1.0, 1.0) * 32767).astype("<i2"), core.dataset.fs


def episode_wav(dataset: str, split: str, sounds: str, episode_id: str, pose) -> bytes:
    """``episode_pcm`` as a WAV: stereo (left first), 16-bit PCM at the dataset's rate."""
    pcm, fs = episode_pcm(dataset, split, sounds, episode_id, pose)
    buf = io.BytesIO()
    with wave.open(buf, "wb") as out:
        out.setnchannels(2)
        out.setsampwidth(2)
        out.setframerate(fs)
        out.writeframes(pcm.T.tobytes())  # frames interleave the ears
    return buf.getvalue()
