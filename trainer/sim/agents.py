"""Reference agents that need no learning: the oracle (shortest path) and SoundSpaces' random agent.

Both read the simulator's state (they are baselines and test instruments, not policies): the
oracle follows the hop-shortest, fewest-turn path and calls STOP on the goal; the random agent
picks MOVE_FORWARD / TURN_LEFT / TURN_RIGHT uniformly and calls STOP when it stands on the goal,
as SoundSpaces' random baseline does.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .env import AudioGoalCore, AudioGoalVectorEnv
from .navgraph import MOVE_FORWARD, STOP, TURN_RIGHT

AGENTS = ("random", "oracle")


def oracle_action(core: AudioGoalCore, i: int) -> int:
    agent = core.agents[i]
    graph = core.dataset.scene(agent.episode.scene_id).graph
    return graph.oracle_action(agent.node, agent.heading, agent.episode.goal)


def random_action(core: AudioGoalCore, i: int, rng: np.random.Generator) -> int:
    agent = core.agents[i]
    if agent.node == agent.episode.goal:
        return STOP
    return int(rng.integers(MOVE_FORWARD, TURN_RIGHT + 1))


Policy = Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray]


class Stopped(Exception):
    """``play_episodes`` was asked to stop before its episodes were all played."""


def play_episodes(
    env: AudioGoalVectorEnv,
    policy: Policy,
    num_episodes: int,
    seed: int = 0,
    progress: Callable[[int], object] | None = None,
    record_frames: int = 0,
    should_stop: Callable[[], bool] | None = None,
) -> list[dict]:
    """Final infos of the first ``num_episodes`` episodes the env hands out, in order.

    ``policy(obs, starts)`` gets the batched observations and which rows just started an
    episode (to reset a recurrent state) and returns one action per row. With
    ``record_frames=K`` the first K episodes also carry their observations under ``"frames"``.
    The vector env hands episodes out in row order, so for a fixed episode list the k-th result
    is the k-th episode; rows keep playing past the quota (an env never idles) but those
    episodes are not counted. ``should_stop`` is asked before every step; when it says yes,
    ``Stopped`` is raised.
    """
    n = env.num_envs
    obs, _ = env.reset(seed=seed)
    rows = list(range(n))  # issue number of the episode each row plays
    issued = n
    frames: dict[int, list] = {k: [] for k in range(min(record_frames, n))}
    starts = np.ones(n, dtype=bool)
    results: dict[int, dict] = {}
    while len(results) < num_episodes:
        if should_stop is not None and should_stop():
            raise Stopped(f"stopped after {len(results)} of {num_episodes} episodes")
        for i in range(n):
            if rows[i] in frames:
                frames[rows[i]].append({k: v[i].copy() for k, v in obs.items()})
        actions = policy(obs, starts)
        obs, _, terminated, truncated, infos = env.step(actions)
        starts = terminated | truncated
        if not starts.any():
            continue
        final = infos["final_info"]
        for i in np.flatnonzero(starts):
            k = rows[i]
            if k < num_episodes:
                results[k] = {key: v[i] for key, v in final.items() if not key.startswith("_")}
                if k in frames:
                    frames[k].append(infos["final_obs"][i])
                    results[k]["frames"] = frames.pop(k)
                if progress is not None:
                    progress(1)
            rows[i] = issued
            if issued < record_frames:
                frames[issued] = []
            issued += 1
    return [results[k] for k in range(num_episodes)]


def run_agent(
    agent: str,
    dataset: str = "replica-like",
    split: str = "val",
    sounds: str = "heard",
    num_episodes: int | None = None,
    num_envs: int = 32,
    seed: int = 0,
    progress=None,
    **env_kwargs,
) -> list[dict]:
    """Final infos of ``num_episodes`` episodes (default: all fixed ones) played by ``agent``.

    Observations are switched off unless asked for: these agents do not look.
    """
    if agent not in AGENTS:
        raise ValueError(f"agent={agent!r} is not one of {AGENTS}")
    env_kwargs = {"visual": "none", "audio": False, **env_kwargs}
    env = AudioGoalVectorEnv(
        num_envs=num_envs, dataset=dataset, split=split, sounds=sounds, copy=False, **env_kwargs
    )
    core = env.core
    total = num_episodes or len(core.fixed_episodes or ()) or 100
    rng = np.random.default_rng(seed)

    def policy(obs, starts) -> np.ndarray:
        if agent == "oracle":
            return np.array([oracle_action(core, i) for i in range(num_envs)])
        return np.array([random_action(core, i, rng) for i in range(num_envs)])

    return play_episodes(env, policy, total, seed=seed, progress=progress)
