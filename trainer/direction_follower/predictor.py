"""The Direction Follower's DoA predictor: SoundSpaces' AudioCNN with a 36-bin direction head
and a stop head, its metrics and its training."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..models.encoders import AudioCNN
from .labels import DoASamples, sample_doa_data

NUM_DIRECTION_BINS = 36  # 10 degrees each; a multiple of 4, so a 90-degree turn is a bin shift
# P(at goal) above which the agent calls STOP. It is asked on every step (~80 per episode), so
# false alarms add up: on tiny val 0.4 % of the episodes stop off the goal (2.2 % at 0.5).
STOP_THRESHOLD = 0.8

Progress = Callable[[str, int], Callable[[int], object]]


def bin_centres(num_bins: int) -> np.ndarray:
    """Angle (rad) each direction bin stands for: bin b is centred on b * 360 / num_bins deg."""
    return np.arange(num_bins) * 2 * math.pi / num_bins


def world_log_probs(probs: np.ndarray, heading: np.ndarray | int) -> np.ndarray:
    """Log-probabilities over plan-frame bins of DoA probabilities (..., B) relative to heading.

    Relative bin b points b * width + 90 deg * (heading + 1) in the plan frame (heading 0 faces
    +y, the plan's 90 deg), so a heading is a shift by B / 4 bins.
    """
    bins = probs.shape[-1]
    shift = (np.asarray(heading)[..., None] + 1) * (bins // 4)
    index = np.broadcast_to((np.arange(bins) - shift) % bins, probs.shape)
    return np.log(np.take_along_axis(probs, index, axis=-1) + 1e-8)


def angle_bins(angle: torch.Tensor, num_bins: int) -> torch.Tensor:
    """Nearest direction bin of angles in radians."""
    return torch.round(angle / (2 * math.pi / num_bins)).long() % num_bins


class DirectionPredictor(nn.Module):
    """AudioCNN trunk; heads for the DoA (``num_bins`` classes, relative to the heading) and STOP.

    ``forward`` takes spectrograms (B, F, T, 2) and returns direction logits (B, num_bins) and
    stop logits (B,).
    """

    def __init__(self, freq: int, time: int, num_bins: int = NUM_DIRECTION_BINS):
        super().__init__()
        if num_bins % 4:
            raise ValueError(f"num_bins={num_bins} must be a multiple of 4 (90-degree turns)")
        self.config = {"freq": freq, "time": time, "num_bins": num_bins}
        self.num_bins = num_bins
        self.audio_encoder = AudioCNN(freq, time)
        self.direction_head = nn.Linear(512, num_bins)
        self.stop_head = nn.Linear(512, 1)
        self.training_stats: dict[str, float] = {}  # filled by train_direction_predictor

    def forward(self, spectrogram: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.audio_encoder({"spectrogram": spectrogram})
        return self.direction_head(features), self.stop_head(features).squeeze(-1)

    @torch.no_grad()
    def predict(self, spectrogram: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Direction probabilities (B, num_bins) relative to the heading and P(at goal) (B,)."""
        device = next(self.parameters()).device
        logits, stop = self(torch.as_tensor(spectrogram, dtype=torch.float32, device=device))
        return logits.softmax(-1).cpu().numpy(), stop.sigmoid().cpu().numpy()

    def save(self, path: str | Path) -> None:
        content = {"config": self.config, "stats": self.training_stats}
        torch.save({**content, "state_dict": self.state_dict()}, path)

    @classmethod
    def load(cls, path: str | Path) -> DirectionPredictor:
        content = torch.load(path, map_location="cpu", weights_only=True)
        model = cls(**content["config"])
        model.load_state_dict(content["state_dict"])
        model.training_stats = content["stats"]
        return model


def _angle_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (a - b))))


def doa_metrics(predictor: DirectionPredictor, samples: DoASamples) -> dict[str, float]:
    """Held-out quality of a predictor on samples from ``sample_doa_data``.

    Mean angular errors (deg, off the goal) of: one look (the most likely bin); one look with
    front and back folded together (all that one look can tell on a spherical head); and two
    looks, the second after a quarter turn towards the sound's side, fused as the agent does.
    Stop: accuracy, recall on the goal, false alarms off it.
    """
    probs, p_stop = predictor.predict(samples.spectrogram)
    centres = bin_centres(predictor.num_bins)
    one_look = centres[probs.argmax(-1)]
    off = ~samples.at_goal
    err = _angle_error(one_look, samples.angle)
    mirror = _angle_error(math.pi - one_look, samples.angle)
    headings = np.arange(4)
    looks = world_log_probs(probs.reshape(-1, 4, predictor.num_bins), headings)  # (R, 4, B)
    turn = np.where(np.sin(one_look.reshape(-1, 4)) >= 0, 1, -1)
    second = np.take_along_axis(looks, ((headings + turn) % 4)[..., None], axis=1)
    two_looks = centres[(looks + second).argmax(-1)] - (headings + 1) * math.pi / 2
    stop = p_stop > STOP_THRESHOLD
    return {
        "doa_error_deg": float(np.degrees(err[off].mean())),
        "doa_error_folded_deg": float(np.degrees(np.minimum(err, mirror)[off].mean())),
        "doa_error_two_looks_deg": float(
            np.degrees(_angle_error(two_looks.reshape(-1), samples.angle)[off].mean())
        ),
        "stop_accuracy": float((stop == samples.at_goal).mean()),
        "stop_recall": float(stop[samples.at_goal].mean()),
        "stop_false_alarm": float(stop[off].mean()),
    }


def train_direction_predictor(
    dataset: str,
    sounds: str = "heard",
    num_nodes: int = 2000,
    epochs: int = 6,
    seed: int = 0,
    progress: Progress | None = None,
    batch_size: int = 64,
    lr: float = 1e-3,
) -> DirectionPredictor:
    """A DirectionPredictor trained on ``num_nodes`` train-split receivers (x 4 headings).

    Loss: cross-entropy over the direction bins (off the goal only: there the DoA is undefined)
    plus the stop head's binary cross-entropy. Adam; deterministic given the seed on CPU.
    ``progress(label, total)`` returns a callback advanced per receiver, then per epoch.
    ``predictor.training_stats`` records the sample count and the seconds spent.
    """
    t0 = time.perf_counter()
    samples = sample_doa_data(
        dataset, "train", sounds, num_nodes, seed, progress and progress("DoA samples", num_nodes)
    )
    t_data = time.perf_counter() - t0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        predictor = DirectionPredictor(*samples.spectrogram.shape[1:3])
    x = torch.from_numpy(samples.spectrogram)
    bins = angle_bins(torch.from_numpy(samples.angle), predictor.num_bins)
    at_goal = torch.from_numpy(samples.at_goal).float()
    optimizer = torch.optim.Adam(predictor.parameters(), lr=lr)
    shuffle = torch.Generator().manual_seed(seed)
    step = progress and progress("epochs", epochs)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=shuffle).split(batch_size):
            logits, stop = predictor(x[idx])
            off = 1.0 - at_goal[idx]
            ce = nn.functional.cross_entropy(logits, bins[idx], reduction="none")
            loss = (ce * off).sum() / off.sum().clamp(min=1.0)
            loss = loss + nn.functional.binary_cross_entropy_with_logits(stop, at_goal[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        if step is not None:
            step(1)
    predictor.training_stats = {
        "samples": len(samples),
        "receivers": num_nodes,
        "epochs": epochs,
        "data_seconds": t_data,
        "train_seconds": time.perf_counter() - t0 - t_data,
    }
    return predictor
