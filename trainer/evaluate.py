"""Evaluation on the fixed val/test episodes, and the modality probe.

As SoundSpaces: actions are sampled from the policy (``deterministic=True`` for greedy), every
fixed episode is played once, and the summary reports the mean of SPL, SR, SNA and SoftSPL
with a 95 % interval over episodes. ``blank="audio"`` or ``"visual"`` zeroes that input: the
same checkpoint evaluated with one sense removed tells how much it relies on it, which the
learned beta_v / beta_a only hint at.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from .config import RunConfig
from .models.policy import HIDDEN_SIZE, AudioNavPolicy
from .sim.agents import play_episodes
from .sim.datasets import resolve_dataset
from .sim.env import AudioGoalVectorEnv
from .tracking import EpisodeRecord

BLANKS = ("audio", "visual")
SUMMARY_KEYS = {"spl": "spl", "sr": "success", "sna": "sna", "softspl": "softspl"}


def mean_interval(values) -> tuple[float, float]:
    """Mean and the half-width of its 95 % normal interval."""
    v = np.asarray(values, dtype=np.float64)
    half = 1.96 * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0
    return float(v.mean()), float(half)


def summarize(records: list[EpisodeRecord]) -> dict[str, float]:
    """{"episodes": n, "spl": mean, "spl_ci95": half-width, "sr", "sna", "softspl" alike}."""
    out: dict[str, float] = {"episodes": len(records)}
    for name, attr in SUMMARY_KEYS.items():
        mean, half = mean_interval([getattr(r, attr) for r in records])
        out[name], out[f"{name}_ci95"] = mean, half
    return out


def episode_record(
    info: dict, env: AudioGoalVectorEnv, split: str, sounds: str, **extra
) -> EpisodeRecord:
    """An EpisodeRecord of a finished episode's final info (the shortest path recomputed)."""
    graph = env.core.dataset.scene(info["scene_id"]).graph
    start = graph.nearest_node(np.array(info["trajectory"][0][:2]))
    goal = graph.nearest_node(np.array(info["goal_position"]))
    heading = int(info["trajectory"][0][2]) // 90
    best = graph.positions[graph.shortest_path(start, heading, goal)]
    return EpisodeRecord(
        episode_id=str(info["episode_id"]),
        scene_id=str(info["scene_id"]),
        split=split,
        sounds=sounds,
        sound=str(info["sound"]),
        success=float(info["success"]),
        spl=float(info["spl"]),
        sna=float(info["sna"]),
        softspl=float(info["softspl"]),
        num_steps=int(info["num_steps"]),
        num_action=int(info["num_action"]),
        geodesic_distance=float(info["geodesic_distance"]),
        distance_to_goal=float(info["distance_to_goal"]),
        trajectory=[[float(x), float(y), int(h)] for x, y, h in info["trajectory"]],
        shortest_path=best.round(4).tolist(),
        frames=info.get("frames"),
        **extra,
    )


def policy_actor(
    policy: AudioNavPolicy, num_envs: int, deterministic: bool, blank: str | None, device
):
    """A ``play_episodes`` policy around a recurrent network (state reset where episodes start)."""
    hidden = torch.zeros(num_envs, HIDDEN_SIZE, device=device)

    def act(obs: dict[str, np.ndarray], starts: np.ndarray) -> np.ndarray:
        nonlocal hidden
        tensors = {k: torch.as_tensor(v, device=device) for k, v in obs.items()}
        if blank == "audio" and "spectrogram" in tensors:
            tensors["spectrogram"] = torch.zeros_like(tensors["spectrogram"])
        if blank == "visual":
            for k in ("depth", "rgb"):
                if k in tensors:
                    tensors[k] = torch.zeros_like(tensors[k])
        masks = torch.as_tensor(~starts, dtype=torch.float32, device=device).view(-1, 1)
        with torch.no_grad():
            _, action, _, hidden = policy.act(tensors, hidden, masks, deterministic)
        return action.cpu().numpy()

    return act


def evaluate(
    policy: AudioNavPolicy,
    config: RunConfig,
    split: str = "val",
    sounds: str | None = None,
    num_episodes: int | None = None,
    deterministic: bool | None = None,
    blank: str | None = None,
    record_frames: int = 0,
    seed: int = 0,
    num_envs: int = 8,
    device: str | torch.device = "cpu",
    progress: Callable[[int], object] | None = None,
    checkpoint_update: int | None = None,
) -> tuple[dict[str, float], list[EpisodeRecord]]:
    """Play the first ``num_episodes`` fixed episodes of ``split``; (summary, records)."""
    if split not in ("val", "test"):
        raise ValueError(f"split={split!r}: evaluation uses the fixed 'val' or 'test' episodes")
    if blank is not None and blank not in BLANKS:
        raise ValueError(f"blank={blank!r} is not one of {BLANKS}")
    sounds = sounds or config.sounds
    available = len(resolve_dataset(config.dataset).episodes(split, sounds))
    n = min(num_episodes or available, available)
    envs = max(1, min(num_envs, n))
    env = AudioGoalVectorEnv(
        num_envs=envs,
        dataset=config.dataset,
        split=split,
        sounds=sounds,
        visual=config.visual,
        audio=config.audio,
        max_episode_steps=config.eval_max_episode_steps,
        copy=False,
    )
    greedy = config.eval_deterministic if deterministic is None else deterministic
    policy.eval()
    actor = policy_actor(policy, envs, greedy, blank, device)
    infos = play_episodes(env, actor, n, seed=seed, progress=progress, record_frames=record_frames)
    records = [
        episode_record(i, env, split, sounds, checkpoint_update=checkpoint_update, blank=blank)
        for i in infos
    ]
    return summarize(records), records
