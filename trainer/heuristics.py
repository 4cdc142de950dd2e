"""The Direction Follower baseline of SoundSpaces (Chen et al., ECCV 2020, Sec. 5).

A direction-of-arrival (DoA) predictor, SoundSpaces' AudioCNN with a direction head and a stop
head, is trained with supervision from the simulator's geometry; the agent then repeatedly
predicts the DoA, sets a waypoint ``K`` metres along it, walks towards it with the graph planner
and calls STOP when the stop classifier says it stands on the goal.

Three choices go beyond that description; all three come from this simulator's head, a sphere
(sim/binaural.py), on which a source and its front/back mirror image sound the same:

* the direction head classifies 36 bins instead of regressing (cos, sin): one look leaves
  front and back undecided, which a classifier states with two modes while a regression
  averages them into a sideways vector;
* a DoA fix takes two looks: the agent turns 90 degrees towards the sound's side and listens
  again; the mirror axis turns with the head, so the product of the two distributions keeps
  the true direction (one turn per fix);
* between fixes the agent re-aims its waypoint on every step from the current look, keeping
  the front/back mode nearer its previous estimate. Walking to a fixed waypoint K metres out
  makes the lattice planner's L-shaped paths circle a goal they never step on.

The stop head is queried on every step for the same reason. On tiny val (500 episodes) a
fixed waypoint from one look gives SR 0.59 / SPL 0.33, from two looks 0.75 / 0.59, and the
re-aimed waypoint 0.90 / 0.70 (one predictor, STOP above 0.5).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .models.encoders import AudioCNN
from .sim import (
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    AcousticModel,
    AudioGoalVectorEnv,
    Policy,
    ProceduralDataset,
    audio_fft_size,
    binaural_audio,
    binaural_spectrogram,
    head_frame,
    play_episodes,
    resolve_dataset,
)

NUM_DIRECTION_BINS = 36  # 10 degrees each; a multiple of 4, so a 90-degree turn is a bin shift
# P(at goal) above which the agent calls STOP. It is asked on every step (~80 per episode), so
# false alarms add up: on tiny val 0.4 % of the episodes stop off the goal (2.2 % at 0.5).
STOP_THRESHOLD = 0.8
# Receivers per sampled goal: the goal itself (the stop positives, 1 in 8), two within two hops
# (the stop head's hard negatives) and five anywhere in the scene.
NEAR_GOAL_RECEIVERS, NEAR_GOAL_HOPS = 2, 2
OTHER_RECEIVERS = 5
# von Mises concentration of the prior around the previous DoA estimate when re-aiming:
# exp(2 cos) favours the mode nearer the previous estimate 55 : 1 over its mirror image.
PRIOR_CONCENTRATION = 2.0

Progress = Callable[[str, int], Callable[[int], object]]


# --------------------------------------------------------------------------------------------
# Ground truth


def direction_of_arrival(
    model: AcousticModel, source: np.ndarray, receiver: np.ndarray
) -> np.ndarray:
    """Plan-frame unit vector (2,) from the receiver towards where the main sound comes from.

    The main path is the direct sound when the source is in sight, else the sound diffracted
    around door jambs (arriving from the last corner); the straight line to the source when
    neither exists. A source on the receiver gives the zero vector (no direction).
    """
    paths, _ = model.paths(source, receiver)
    for kind in ("direct", "diffracted"):
        if kind in paths.kind:
            d = paths.direction[paths.kind.index(kind), :2]
            break
    else:
        d = np.asarray(source, dtype=np.float64)[:2] - np.asarray(receiver, dtype=np.float64)[:2]
    norm = np.linalg.norm(d)
    return d / norm if norm > 1e-9 else np.zeros(2)


def relative_angle(direction: np.ndarray, heading: int) -> float:
    """Angle (rad, in (-pi, pi], positive to the left) of a plan direction seen from a heading."""
    forward, left = head_frame(math.radians(90.0 * heading))
    return math.atan2(float(direction @ left[:2]), float(direction @ forward[:2]))


def _procedural(dataset) -> ProceduralDataset:
    if not isinstance(dataset, ProceduralDataset):
        raise ValueError(
            f"dataset {dataset.name!r}: DoA labels need the simulator's floor plans, which only "
            "the procedural datasets (replica-like, mp3d-like, tiny) have"
        )
    return dataset


def doa_labels(
    dataset: ProceduralDataset, scene_id: str, goal: int, receivers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """DoA angles (R, 4 headings) relative to each heading, and at_goal (R,) = receiver is goal."""
    model = _procedural(dataset).acoustics(scene_id)
    pos = dataset.scene(scene_id).graph.positions
    angles = np.zeros((len(receivers), 4))
    for i, r in enumerate(receivers):
        d = direction_of_arrival(model, pos[goal], pos[r])
        angles[i] = [relative_angle(d, k) for k in range(4)]
    return angles, np.asarray(receivers) == goal


@dataclass
class DoASamples:
    """Spectrograms (N, F, T, 2) with their DoA angle (N,) rad and at_goal (N,) labels.

    Rows 4r .. 4r + 3 are headings 0 .. 3 of one receiver node.
    """

    spectrogram: np.ndarray
    angle: np.ndarray
    at_goal: np.ndarray

    def __len__(self) -> int:
        return len(self.angle)


def sample_doa_data(
    dataset: str,
    split: str = "train",
    sounds: str = "heard",
    num_nodes: int = 1000,
    seed: int = 0,
    progress: Callable[[int], object] | None = None,
) -> DoASamples:
    """Labelled spectrograms of ``num_nodes`` receiver nodes (4 headings each) of ``split``.

    Goals are drawn uniformly over the split's nodes, a sound per goal from the split's sounds;
    the spectrograms are made exactly as the env makes them.
    """
    ds = _procedural(resolve_dataset(dataset))
    rng = np.random.default_rng(seed)
    scene_ids = ds.scene_ids(split)
    sizes = np.array([ds.scene(s).graph.num_nodes for s in scene_ids], dtype=np.float64)
    names = ds.sound_names(split, sounds)
    fft_size = audio_fft_size(ds.fs)
    specs, angles, at_goal = [], [], []
    done = 0
    while done < num_nodes:
        scene_id = scene_ids[rng.choice(len(scene_ids), p=sizes / sizes.sum())]
        graph = ds.scene(scene_id).graph
        goal = int(rng.integers(graph.num_nodes))
        hops = graph.hops[goal]
        near = np.flatnonzero((hops >= 1) & (hops <= NEAR_GOAL_HOPS))
        receivers = np.concatenate(
            [
                [goal],
                rng.choice(near, NEAR_GOAL_RECEIVERS),
                rng.integers(graph.num_nodes, size=OTHER_RECEIVERS),
            ]
        )[: num_nodes - done]
        clip = ds.sounds.spectrum(names[int(rng.integers(len(names)))], fft_size)
        rirs = ds.rirs(scene_id, goal, receivers)
        spec = binaural_spectrogram(binaural_audio(clip, rirs, ds.fs))  # (R, 4, F, T, 2)
        a, g = doa_labels(ds, scene_id, goal, receivers)
        specs.append(spec.reshape(-1, *spec.shape[2:]))
        angles.append(a.reshape(-1))
        at_goal.append(np.repeat(g, 4))
        done += len(receivers)
        if progress is not None:
            progress(len(receivers))
    return DoASamples(
        np.concatenate(specs), np.concatenate(angles).astype(np.float32), np.concatenate(at_goal)
    )


# --------------------------------------------------------------------------------------------
# The predictor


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


# --------------------------------------------------------------------------------------------
# The agent


def direction_follower_policy(
    env: AudioGoalVectorEnv, predictor: DirectionPredictor, k_meters: float = 2.0
) -> Policy:
    """A ``play_episodes`` policy: the Direction Follower on every row of ``env``.

    One forward pass over all rows per step gives P(at goal) and the DoA of each row. A row
    calls STOP when P(at goal) > STOP_THRESHOLD; otherwise it walks, with the graph planner,
    towards the node nearest to K metres along its DoA estimate (never the node it stands on).
    The estimate is fixed by two looks a quarter turn apart when the row starts an episode or
    has spent its step budget, and re-aimed on each step in between from the current look, the
    front/back mode nearer the previous estimate winning (a von Mises prior around it).
    """
    core = env.core
    if not core.audio:
        raise ValueError("the Direction Follower listens: make the env with audio=True")
    shape = tuple(core.dataset.spectrogram_shape[:2])
    if shape != (predictor.config["freq"], predictor.config["time"]):
        raise ValueError(
            f"predictor expects {predictor.config}, the env gives spectrograms {shape}"
        )
    n, bins = env.num_envs, predictor.num_bins
    centres = bin_centres(bins)
    # Steps between two-look fixes: a straight walk to the waypoint and its turns. Re-aiming
    # from one look can lock onto the mirror image when the agent walks away from the sound.
    budget_steps = 2 * math.ceil(k_meters / core.dataset.grid)
    budget = np.zeros(n, dtype=np.int64)
    direction = np.full(n, np.nan)  # world angle of the DoA estimate (rad)
    first_look: list[np.ndarray | None] = [None] * n  # world log-probabilities before the turn

    def waypoint(graph, node: int, angle: float) -> int:
        target = graph.positions[node] + k_meters * np.array([math.cos(angle), math.sin(angle)])
        d = np.linalg.norm(graph.positions - target, axis=1)
        d[node] = np.inf
        return int(d.argmin())

    def policy(obs: dict[str, np.ndarray], starts: np.ndarray) -> np.ndarray:
        probs, p_stop = predictor.predict(obs["spectrogram"])
        actions = np.empty(n, dtype=np.int64)
        for i in range(n):
            agent = core.agents[i]
            graph = core.dataset.scene(agent.episode.scene_id).graph
            if starts[i]:
                budget[i], direction[i], first_look[i] = 0, np.nan, None
            if p_stop[i] > STOP_THRESHOLD:
                actions[i] = STOP
                continue
            look = world_log_probs(probs[i], agent.heading)
            if first_look[i] is not None:  # the second look: the mirror images disagree
                direction[i] = centres[(first_look[i] + look).argmax()]
                first_look[i], budget[i] = None, budget_steps
            elif np.isnan(direction[i]) or budget[i] <= 0:
                # The first look; turn towards the sound's side to listen again.
                first_look[i] = look
                left = math.sin(centres[probs[i].argmax()]) >= 0
                actions[i] = TURN_LEFT if left else TURN_RIGHT
                continue
            else:
                prior = PRIOR_CONCENTRATION * np.cos(centres - direction[i])
                direction[i] = centres[(look + prior).argmax()]
            budget[i] -= 1
            goal = waypoint(graph, agent.node, direction[i])
            actions[i] = graph.oracle_action(agent.node, agent.heading, goal)
        return actions

    return policy


def run_direction_follower(
    dataset: str,
    split: str = "val",
    sounds: str = "heard",
    num_episodes: int | None = None,
    predictor: DirectionPredictor | None = None,
    k_meters: float = 2.0,
    num_envs: int = 16,
    seed: int = 0,
    progress: Callable[[int], object] | None = None,
) -> list[dict]:
    """Final infos of ``num_episodes`` episodes (default: all fixed ones), as ``run_agent``.

    Trains a predictor on the dataset's train split first when none is given.
    """
    if predictor is None:
        predictor = train_direction_predictor(dataset, sounds, seed=seed)
    env = AudioGoalVectorEnv(
        num_envs=num_envs,
        dataset=dataset,
        split=split,
        sounds=sounds,
        visual="none",
        audio=True,
        copy=False,
    )
    total = num_episodes or len(env.core.fixed_episodes or ()) or 100
    policy = direction_follower_policy(env, predictor, k_meters)
    return play_episodes(env, policy, total, seed=seed, progress=progress)
