"""AVNav Lab's simulator: a procedural, self-contained SoundSpaces-style AudioGoal benchmark.

``import trainer.sim`` registers ``avnav/AudioGoal-v0``::

    import gymnasium as gym
    import trainer.sim  # noqa: F401

    env = gym.make("avnav/AudioGoal-v0", dataset="replica-like", split="val")
    vec = gym.make_vec("avnav/AudioGoal-v0", num_envs=16, vectorization_mode="vector_entry_point")

This package imports nothing else of the project (tests/test_architecture.py checks it).
"""

import gymnasium as gym

from .env import AudioGoalEnv, AudioGoalVectorEnv
from .families import FAMILIES, get_family
from .topdown import save_png, top_down_map

ENV_ID = "avnav/AudioGoal-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="trainer.sim.env:AudioGoalEnv",
        vector_entry_point="trainer.sim.env:AudioGoalVectorEnv",
    )

__all__ = [
    "ENV_ID",
    "FAMILIES",
    "AudioGoalEnv",
    "AudioGoalVectorEnv",
    "get_family",
    "save_png",
    "top_down_map",
]
