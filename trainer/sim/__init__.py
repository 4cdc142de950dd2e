"""AVNav Lab's simulator: a procedural, self-contained SoundSpaces-style AudioGoal benchmark.

``import trainer.sim`` registers ``avnav/AudioGoal-v0``::

    import gymnasium as gym
    import trainer.sim  # noqa: F401

    env = gym.make("avnav/AudioGoal-v0", dataset="replica-like", split="val")
    vec = gym.make_vec("avnav/AudioGoal-v0", num_envs=16, vectorization_mode="vector_entry_point")

This package imports nothing else of the project (tests/test_architecture.py checks it).
"""

import gymnasium as gym

# The public interface: what the trainer, the backend and the CLI use. Code outside this
# package imports these names from ``trainer.sim`` only, never a module inside it
# (tests/test_architecture.py checks that), so the modules can be rearranged freely.
from . import cache, sound_split, sounds, spectrum_store, topdown
from .acoustics import AcousticModel
from .agents import Policy, Stopped, oracle_action, play_episodes, random_action, run_agent
from .batched_audio import use_device as use_audio_device
from .binaural import head_frame
from .cache import SIM_VERSION
from .datasets import ProceduralDataset
from .env import AudioGoalCore, AudioGoalEnv, AudioGoalVectorEnv
from .families import FAMILIES, get_family
from .navgraph import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from .observations import audio_fft_size, binaural_audio
from .prewarm import (
    goals,
    planned_bytes,
    planned_rir_bytes,
    prewarm_rirs,
    prewarm_spectra,
    tables,
)
from .resolve import resolve_dataset
from .scene import load_scene
from .soundspaces import export_soundspaces
from .spectrogram import binaural_spectrogram
from .topdown import (
    GOAL,
    SHORTEST_PATH,
    START,
    MapFrame,
    floor_plan,
    path_colours,
    save_png,
    scene_image,
    top_down_map,
)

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
    "GOAL",
    "MOVE_FORWARD",
    "SHORTEST_PATH",
    "SIM_VERSION",
    "START",
    "STOP",
    "TURN_LEFT",
    "TURN_RIGHT",
    "AcousticModel",
    "AudioGoalCore",
    "AudioGoalEnv",
    "AudioGoalVectorEnv",
    "MapFrame",
    "Policy",
    "ProceduralDataset",
    "Stopped",
    "audio_fft_size",
    "binaural_audio",
    "binaural_spectrogram",
    "cache",
    "export_soundspaces",
    "floor_plan",
    "get_family",
    "goals",
    "head_frame",
    "load_scene",
    "oracle_action",
    "path_colours",
    "planned_bytes",
    "planned_rir_bytes",
    "play_episodes",
    "prewarm_rirs",
    "prewarm_spectra",
    "random_action",
    "resolve_dataset",
    "run_agent",
    "save_png",
    "scene_image",
    "sound_split",
    "sounds",
    "spectrum_store",
    "tables",
    "top_down_map",
    "topdown",
    "use_audio_device",
]
