"""The Direction Follower agent: DoA fixes from two looks, a waypoint re-aimed on every step,
the graph planner towards it, STOP when the stop head says so."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..sim import (
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    AudioGoalVectorEnv,
    Policy,
    play_episodes,
)
from .predictor import (
    STOP_THRESHOLD,
    DirectionPredictor,
    bin_centres,
    train_direction_predictor,
    world_log_probs,
)

# von Mises concentration of the prior around the previous DoA estimate when re-aiming:
# exp(2 cos) favours the mode nearer the previous estimate 55 : 1 over its mirror image.
PRIOR_CONCENTRATION = 2.0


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
