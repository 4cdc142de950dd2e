"""Reference agents that need no learning: the oracle (shortest path) and SoundSpaces' random agent.

Both read the simulator's state (they are baselines and test instruments, not policies): the
oracle follows the hop-shortest, fewest-turn path and calls STOP on the goal; the random agent
picks MOVE_FORWARD / TURN_LEFT / TURN_RIGHT uniformly and calls STOP when it stands on the goal,
as SoundSpaces' random baseline does.
"""

from __future__ import annotations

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
    env.reset(seed=seed)
    # rows[i]: the issue number of the episode row i plays. The vector env hands episodes out
    # in row order, so numbers match the fixed list; episodes past ``total`` are not counted.
    rows = list(range(num_envs))
    issued = num_envs
    results: dict[int, dict] = {}
    while len(results) < total:
        if agent == "oracle":
            actions = [oracle_action(core, i) for i in range(num_envs)]
        else:
            actions = [random_action(core, i, rng) for i in range(num_envs)]
        _, _, _, _, infos = env.step(actions)
        if "final_info" not in infos:
            continue
        final = infos["final_info"]
        for i in np.flatnonzero(infos["_final_info"]):
            if rows[i] < total:
                results[rows[i]] = {k: v[i] for k, v in final.items() if not k.startswith("_")}
                if progress is not None:
                    progress(1)
            rows[i] = issued
            issued += 1
    return [results[k] for k in range(total)]
