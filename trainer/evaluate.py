"""Evaluation on the fixed val/test episodes, and the modality probe.

As SoundSpaces: actions are sampled from the policy (``deterministic=True`` for greedy) and
every fixed episode is played once per *draw*. Evaluation is deterministic and owns its
randomness: episode ``e`` of draw ``k`` samples its actions from a ``torch.Generator`` seeded
from (``seed + k``, ``e``), so the same checkpoint, split, sounds and seed give the same
per-episode records in any process, with any number of threads, after any other evaluation, and
a training run's random state is never read or advanced.

The modality probe (``blank="audio"`` or ``"visual"``) replaces one input and plays the same
episodes again: how much the agent's score falls tells how much it relies on that sense, which
the learned beta_v / beta_a only hint at. ``blank_mode`` says what replaces it:
``"shuffle"`` (default) the same modality observed at the start of another episode of the split,
drawn anew each step (a real observation that says nothing about this episode); ``"mean"`` the
mean of those start observations; ``"zero"`` zeros (for depth, "a wall at 0 m everywhere": an
input the network never saw, kept for comparison with earlier results).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from typing import get_args

import numpy as np
import torch

from .config import RunConfig
from .kept_draws import KeptDraws
from .models.policy import HIDDEN_SIZE, AudioNavPolicy
from .sim import AudioGoalVectorEnv, play_episodes, resolve_dataset
from .stats import t_interval
from .tracking import EpisodeRecord, stored_fields

BLANKS = ("audio", "visual")
BLANK_MODES = ("shuffle", "mean", "zero")
MODALITY_KEYS = {"audio": ("spectrogram",), "visual": ("depth", "rgb")}
SUMMARY_KEYS = {"spl": "spl", "sr": "success", "sna": "sna", "softspl": "softspl"}
# Episodes played side by side. Each episode's records do not depend on it (its own generators,
# its own row of the network: tests/test_evaluation.py), and the network's forward, nearly all
# of an evaluation's time, runs 1.6-1.9x more rows per second at 32 than at 8 on 2 cores
# (benchmarks/bench_eval_envs.py).
EVAL_ENVS = 32


def episode_seed(seed: int, episode_id: str, stream: int = 0) -> int:
    """A 63-bit seed for one episode of one draw; ``stream`` 1 is the probe's own stream."""
    words = [seed, zlib.crc32(str(episode_id).encode()), stream]
    return int(np.random.SeedSequence(words).generate_state(2, np.uint64)[0] >> np.uint64(1))


def episode_generator(seed: int, episode_id: str, stream: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(episode_seed(seed, episode_id, stream))


def summarize(records: list[EpisodeRecord]) -> dict:
    """{"episodes": n, "draws": k, "spl": mean, "spl_ci95": half-width, "sr", "sna", "softspl"
    alike, "per_draw": [{"spl", "sr", "sna", "softspl"} per draw]}.

    Means are over every record (equal to the mean of the per-draw means: each draw plays the
    same episodes); the interval is the Student-t interval over episodes of each episode's mean
    over draws, i.e. the uncertainty of this one checkpoint's score, not of a method.
    """
    draws = sorted({r.draw for r in records})
    out: dict = {"episodes": len({r.episode_id for r in records}), "draws": len(draws)}
    for name, attr in SUMMARY_KEYS.items():
        by_episode: dict[str, list[float]] = {}
        for r in records:
            by_episode.setdefault(r.episode_id, []).append(getattr(r, attr))
        interval = t_interval([np.mean(v) for v in by_episode.values()], over="episodes")
        out[name] = float(np.mean([getattr(r, attr) for r in records]))
        out[f"{name}_ci95"] = interval.half
    out["per_draw"] = [
        {
            name: float(np.mean([getattr(r, attr) for r in records if r.draw == d]))
            for name, attr in SUMMARY_KEYS.items()
        }
        for d in draws
    ]
    return out


def _plain(hint, value):
    """An info value as the record's field type declares it (numpy scalars become Python's)."""
    if value is None:
        return None
    for kind in (str, int, float):
        if hint is kind or kind in get_args(hint):
            return kind(value)
    return value


def episode_record(info: dict, split: str, sounds: str, **extra) -> EpisodeRecord:
    """The EpisodeRecord of a finished episode's final info: every field the info carries
    (by the record's declaration), the rest from the arguments."""
    values = {name: _plain(hint, info[name]) for name, hint, _ in stored_fields() if name in info}
    values["trajectory"] = [[float(x), float(y), int(h)] for x, y, h in info["trajectory"]]
    values["shortest_path"] = [[round(x, 4), round(y, 4)] for x, y in info["shortest_path"]]
    return EpisodeRecord(**values, split=split, sounds=sounds, frames=info.get("frames"), **extra)


def _env(
    config: RunConfig, split: str, sounds: str, num_envs: int, audio: bool | None = None
) -> AudioGoalVectorEnv:
    return AudioGoalVectorEnv(
        num_envs=num_envs,
        dataset=config.dataset,
        split=split,
        sounds=sounds,
        visual=config.visual,
        audio=config.audio if audio is None else audio,
        max_episode_steps=config.eval_max_episode_steps,
        copy=False,
    )


def observation_bank(
    config: RunConfig, split: str, sounds: str, keys: tuple[str, ...], num_episodes: int
) -> dict[str, np.ndarray]:
    """The start observation of each of the first ``num_episodes`` fixed episodes, by key.

    One env row per episode: a reset hands the fixed episodes out in order and computes their
    first views together (1,000 test episodes: about 100 MB while it runs).
    """
    env = _env(config, split, sounds, num_episodes)
    obs, _ = env.reset(seed=0)
    return {k: obs[k].copy() for k in keys if k in obs}


class Blanker:
    """Replaces one modality's observations in a batch (the modality probe)."""

    def __init__(
        self,
        blank: str,
        mode: str,
        bank: dict[str, np.ndarray],
        bank_ids: list[str],
        device,
        unobserved: dict[str, tuple[int, ...]] | None = None,
    ):
        """``unobserved``: float32 inputs (key: shape of one row) the policy takes but the
        env does not compute, because the blanker replaces them anyway; it adds them."""
        self.keys = MODALITY_KEYS[blank]
        self.mode = mode
        self.device = device
        self.unobserved = unobserved or {}
        self.bank = {k: torch.as_tensor(v, device=device) for k, v in bank.items()}
        self.mean = {k: v.float().mean(dim=0).to(v.dtype) for k, v in self.bank.items()}
        self.index = {e: i for i, e in enumerate(bank_ids)}

    def __call__(self, tensors: dict, episode_ids: list[str], gens: list) -> None:
        rows = self._other_rows(episode_ids, gens) if self.mode == "shuffle" else None
        n = len(episode_ids)
        for k in self.keys:
            if k in tensors:
                shape, dtype = tensors[k].shape[1:], tensors[k].dtype
            elif k in self.unobserved:
                shape, dtype = self.unobserved[k], torch.float32
            else:
                continue
            if self.mode == "zero":
                tensors[k] = torch.zeros((n, *shape), dtype=dtype, device=self.device)
            elif self.mode == "mean":
                tensors[k] = self.mean[k].expand(n, *shape).contiguous()
            else:  # one other episode per row, for depth and RGB alike: a real observation
                tensors[k] = self.bank[k][rows]

    def _other_rows(self, episode_ids: list[str], gens: list) -> list[int]:
        """Per row, a bank row drawn anew each step from every episode but the row's own."""
        n = len(self.index)
        rows = []
        for e, g in zip(episode_ids, gens, strict=True):
            j = int(torch.randint(n - 1, (), generator=g))
            own = self.index.get(e, n)
            rows.append(j + 1 if j >= own else j)
        return rows


def policy_actor(
    policy: AudioNavPolicy,
    env: AudioGoalVectorEnv,
    deterministic: bool,
    seed: int,
    blanker: Blanker | None,
    device,
):
    """A ``play_episodes`` policy around a recurrent network: its state is reset where an
    episode starts, and each episode gets its own action (and probe) generator."""
    n = env.num_envs
    hidden = torch.zeros(n, HIDDEN_SIZE, device=device)
    ids: list[str] = [""] * n
    actions: list[torch.Generator | None] = [None] * n
    probes: list[torch.Generator | None] = [None] * n

    def act(obs: dict[str, np.ndarray], starts: np.ndarray) -> np.ndarray:
        nonlocal hidden
        for i in np.flatnonzero(starts):
            ids[i] = str(env.core.agents[i].episode.episode_id)
            actions[i] = episode_generator(seed, ids[i])
            probes[i] = episode_generator(seed, ids[i], stream=1)
        tensors = {k: torch.as_tensor(v, device=device) for k, v in obs.items()}
        if blanker is not None:
            blanker(tensors, ids, probes)
        masks = torch.as_tensor(~starts, dtype=torch.float32, device=device).view(-1, 1)
        uniforms = None
        if not deterministic:
            uniforms = torch.stack([torch.rand((), generator=g) for g in actions]).to(device)
        with torch.inference_mode():
            _, action, _, hidden = policy.act(tensors, hidden, masks, deterministic, uniforms)
        return action.cpu().numpy()

    return act


def episodes_played(available: int, asked: int | None) -> int:
    """How many of a split's ``available`` fixed episodes an evaluation asking for ``asked``
    (None or 0: all) plays, per draw."""
    return min(asked or available, available)


def evaluate(
    policy: AudioNavPolicy,
    config: RunConfig,
    split: str = "val",
    sounds: str | None = None,
    num_episodes: int | None = None,
    deterministic: bool | None = None,
    blank: str | None = None,
    blank_mode: str = "shuffle",
    record_frames: int = 0,
    seed: int = 0,
    draws: int = 1,
    num_envs: int = EVAL_ENVS,
    device: str | torch.device = "cpu",
    progress: Callable[[int], object] | None = None,
    should_stop: Callable[[], bool] | None = None,
    checkpoint_update: int | None = None,
    kept: KeptDraws | None = None,
    on_kept: Callable[[int], object] | None = None,
) -> tuple[dict, list[EpisodeRecord]]:
    """Play the first ``num_episodes`` fixed episodes of ``split`` ``draws`` times (draw k
    with seed ``seed + k``); returns (summary, records). Raises ``Stopped`` if ``should_stop``
    says so between steps. With ``kept``, a draw kept there is not played again and each draw
    played is kept as soon as it is whole (an interrupted evaluation goes on from there);
    ``progress`` counts a kept draw's episodes too, and ``on_kept`` is told them apart."""
    if split not in ("val", "test"):
        raise ValueError(f"split={split!r}: evaluation uses the fixed 'val' or 'test' episodes")
    if blank is not None and blank not in BLANKS:
        raise ValueError(f"blank={blank!r} is not one of {BLANKS}")
    if blank_mode not in BLANK_MODES:
        raise ValueError(f"blank_mode={blank_mode!r} is not one of {BLANK_MODES}")
    if not (isinstance(draws, int) and draws >= 1):
        raise ValueError(f"draws={draws!r} must be a positive integer")
    sounds = sounds or config.sounds
    dataset = resolve_dataset(config.dataset)
    fixed = dataset.episodes(split, sounds)
    n = episodes_played(len(fixed), num_episodes)
    envs = max(1, min(num_envs, n))
    greedy = config.eval_deterministic if deterministic is None else deterministic
    blanker = None
    if blank is not None and blank_mode == "shuffle" and n < 2:
        raise ValueError(
            f"blank_mode='shuffle' takes the observation of another episode: {n} episode(s) "
            "give none (evaluate at least 2, or use 'mean' or 'zero')"
        )
    # With audio blanked, every spectrogram the env computed would be thrown away, and first
    # visits of spectrograms are most of an evaluation's time: the env plays the same episodes
    # the same way without them, and the blanker supplies the input instead.
    skip_audio = config.audio and blank == "audio"
    done = {k: kept.get(k) for k in range(draws)} if kept is not None else {}
    if blank is not None and any(done.get(k) is None for k in range(draws)):
        bank = {}
        if blank_mode != "zero":
            bank = observation_bank(config, split, sounds, MODALITY_KEYS[blank], n)
        unobserved = {"spectrogram": tuple(dataset.spectrogram_shape)} if skip_audio else {}
        ids = [e.episode_id for e in fixed[:n]]
        blanker = Blanker(blank, blank_mode, bank, ids, device, unobserved)
    policy.eval()
    records = []
    # Each draw's reset(seed) starts the env at episode 0.
    env = None
    for k in range(draws):
        if done.get(k) is not None:
            records += done[k]
            if on_kept is not None:
                on_kept(len(done[k]))
            if progress is not None:
                progress(len(done[k]))
            continue
        if env is None:
            env = _env(config, split, sounds, envs, audio=config.audio and not skip_audio)
        actor = policy_actor(policy, env, greedy, seed + k, blanker, device)
        infos = play_episodes(
            env,
            actor,
            n,
            seed=seed + k,
            progress=progress,
            record_frames=record_frames if k == 0 else 0,
            should_stop=should_stop,
        )
        played = [
            episode_record(
                info,
                split,
                sounds,
                checkpoint_update=checkpoint_update,
                blank=blank,
                blank_mode=blank_mode if blank else None,
                draw=k,
            )
            for info in infos
        ]
        if kept is not None:
            kept.put(k, played)
        records += played
    return summarize(records), records
