"""The AudioGoal environment: ``avnav/AudioGoal-v0`` and its batched vector version.

Both share one engine, :class:`AudioGoalCore`, that steps a batch of agents over a dataset split
and fills observation buffers from the caches; the single env is a batch of one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import sim_pool, spectrum_store
from .audio_tables import SpectrogramTable, rir_table
from .batched_audio import full_spectrum
from .datasets import Dataset
from .episodes import Episode, sample_episode
from .families import check_split
from .metrics import sna, soft_spl, spl
from .navgraph import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from .observations import (
    NodeTable,
    audio_fft_size,
    binaural_audio,
    compute_missing,
    shared_cache,
    sim_threads,
    view_shapes,
)
from .render import IMAGE_SIZE
from .resolve import resolve_dataset
from .topdown import top_down_map

VISUAL_MODES = ("depth", "rgb", "both", "none")
SOUND_SPLITS = ("heard", "unheard", "unheard-original")
SLACK_REWARD = -0.01
SUCCESS_REWARD = 10.0


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


NUM_ACTIONS = 4


def check_actions(actions, count: int) -> np.ndarray:
    """``count`` integer actions in 0..3 as an int64 array, or a ValueError naming the first bad
    one: before any agent moves, so a bad batch changes nothing. Floats (0.2 would truncate to
    STOP), strings and booleans are refused, as SoundSpaces' discrete space would."""
    a = np.asarray(actions)
    if a.dtype.kind not in "iu":  # bool is kind "b", floats "f", strings "U"/"O"
        raise ValueError(
            f"actions must be integers 0 (STOP), 1, 2, 3; got {actions!r} (dtype {a.dtype})"
        )
    if a.size != count:
        raise ValueError(f"expected {count} action(s), got {a.size} (shape {a.shape})")
    a = a.reshape(count).astype(np.int64)
    bad = np.flatnonzero((a < 0) | (a >= NUM_ACTIONS))
    if bad.size:
        i = int(bad[0])
        where = f" (row {i})" if count > 1 else ""
        raise ValueError(f"action {int(a[i])}{where} is not one of 0 (STOP), 1, 2, 3")
    return a


@dataclass(slots=True)
class _Agent:
    episode: Episode
    neighbors: np.ndarray
    positions: np.ndarray
    hops_to_goal: np.ndarray
    node: int
    heading: int
    distance: float  # geodesic metres to the goal now
    views: NodeTable | None
    spectra: NodeTable | None
    steps: int = 0
    path_length: float = 0.0
    collisions: int = 0
    success: bool = False  # called STOP on the goal
    trajectory: list = field(default_factory=list)
    best: list | None = None  # the episode's shortest path (x, y), found when first asked


class AudioGoalCore:
    """A batch of AudioGoal agents over one dataset split (the engine behind both envs)."""

    def __init__(
        self,
        dataset: str = "replica-like",
        split: str = "train",
        sounds: str = "heard",
        visual: str = "depth",
        audio: bool = True,
        max_episode_steps: int = 500,
        num_agents: int = 1,
        sound_folder: str | None = None,
        allow_pickle: bool = False,
    ):
        check_split(split)
        if sounds not in SOUND_SPLITS:
            raise ValueError(f"sounds={sounds!r} is not one of {SOUND_SPLITS}")
        if visual not in VISUAL_MODES:
            raise ValueError(f"visual={visual!r} is not one of {VISUAL_MODES}")
        if not isinstance(audio, bool | np.bool_):
            raise ValueError(f"audio={audio!r} must be True or False")
        if not (isinstance(max_episode_steps, int) and max_episode_steps > 0):
            raise ValueError(f"max_episode_steps={max_episode_steps!r} must be a positive integer")
        if not (isinstance(num_agents, int) and num_agents > 0):
            raise ValueError(f"num_envs={num_agents!r} must be a positive integer")
        self.dataset: Dataset = resolve_dataset(dataset, sound_folder, allow_pickle)
        # What the simulator's worker processes rebuild the same dataset from (sim_pool.py).
        self._dataset_args = (dataset, sound_folder, allow_pickle)
        self.split, self.sounds = split, sounds
        self.depth = visual in ("depth", "both")
        self.rgb = visual in ("rgb", "both")
        if self.depth or self.rgb:
            self.dataset.require_views()
        self.audio = bool(audio)
        self.max_episode_steps = max_episode_steps
        self.num_agents = num_agents
        self.scene_ids = self.dataset.scene_ids(split)
        self.sound_names = self.dataset.sound_names(split, sounds)
        self.fixed_episodes = self.dataset.episodes(split, sounds)
        self._episode_index = {e.episode_id: e for e in self.fixed_episodes or ()}
        self._cursor = 0
        self._sampled = 0
        self._views = shared_cache("views")
        self._spectra = shared_cache("audio")
        self._rirs = shared_cache("rirs")
        self._clips: dict[str, np.ndarray] = {}  # full spectra of the sounds (batched_audio)
        self._sound_source = str(sound_folder or "procedural")
        self._fft_size = audio_fft_size(self.dataset.fs)
        # A bad $AVNAV_SIM_THREADS or $AVNAV_SIM_PROCESSES fails here, not at a step. The
        # worker processes start now, before any table exists (sim_pool.py), for batches of
        # agents only (one agent asks for one observation at a time: the dashboard's frames);
        # the goals' RIR tables are then files they fill in place.
        sim_pool.processes_setting()
        self._workers = self.audio and num_agents > 1 and sim_pool.pool(sim_threads()) is not None
        self.single_observation_space = self._observation_space()
        self.buffers = {
            k: np.zeros((num_agents, *s.shape), dtype=s.dtype)
            for k, s in self.single_observation_space.spaces.items()
        }
        self.agents: list[_Agent | None] = [None] * num_agents

    def _observation_space(self) -> spaces.Dict:
        s = {}
        size = (IMAGE_SIZE, IMAGE_SIZE)
        if self.depth:
            s["depth"] = spaces.Box(0.0, 1.0, (*size, 1), np.float32)
        if self.rgb:
            s["rgb"] = spaces.Box(0, 255, (*size, 3), np.uint8)
        if self.audio:
            s["spectrogram"] = spaces.Box(0.0, np.inf, self.dataset.spectrogram_shape, np.float32)
        return spaces.Dict(s)

    # ---- episodes --------------------------------------------------------------------------

    def next_episode(self, rng: np.random.Generator) -> Episode:
        """The next fixed episode in order (val/test), or a random one (train)."""
        if self.fixed_episodes and self.split == "train":  # SoundSpaces' fixed train set
            return self.fixed_episodes[int(rng.integers(len(self.fixed_episodes)))]
        if self.fixed_episodes:
            ep = self.fixed_episodes[self._cursor % len(self.fixed_episodes)]
            self._cursor += 1
            return ep
        scene = self.dataset.scene(self.scene_ids[int(rng.integers(len(self.scene_ids)))])
        self._sampled += 1
        return sample_episode(rng, scene, self.sound_names, f"train-{self._sampled}")

    def episode(self, episode_id: str) -> Episode:
        if episode_id not in self._episode_index:
            raise ValueError(f"episode_id={episode_id!r} is not among the {self.split} episodes")
        return self._episode_index[episode_id]

    def restart(self, start: int = 0) -> None:
        """Hand the fixed episodes out again from episode ``start`` (mod their number)."""
        count = len(self.fixed_episodes or ()) or 1
        self._cursor = int(start) % count
        self._sampled = 0

    # Fields of an agent that stepping changes; with its episode they are the whole agent.
    _MOVING = ("node", "heading", "distance", "steps", "path_length", "collisions", "success")

    def state(self) -> dict:
        """Every agent's episode and progress, in plain data (a checkpoint of the batch)."""
        agents = []
        for agent in self.agents:
            if agent is None:
                agents.append(None)
                continue
            # Plain Python numbers: checkpoints load with weights_only=True (no numpy scalars).
            moving = {k: _plain(getattr(agent, k)) for k in self._MOVING}
            episode = {k: _plain(v) for k, v in asdict(agent.episode).items()}
            trajectory = [[float(x), float(y), int(h)] for x, y, h in agent.trajectory]
            agents.append({"episode": episode, **moving, "trajectory": trajectory})
        return {"cursor": self._cursor, "sampled": self._sampled, "agents": agents}

    def load_state(self, state: dict) -> None:
        """Put every agent back where ``state`` saw it and fill the observation buffers."""
        if len(state["agents"]) != self.num_agents:
            raise ValueError(
                f"the saved state holds {len(state['agents'])} agents, this env {self.num_agents}"
            )
        self._cursor, self._sampled = int(state["cursor"]), int(state["sampled"])
        for i, saved in enumerate(state["agents"]):
            if saved is None:
                self.agents[i] = None
                continue
            self.start(i, Episode(**saved["episode"]))
            agent = self.agents[i]
            for k in self._MOVING:
                setattr(agent, k, saved[k])
            agent.trajectory = [(float(x), float(y), int(h)) for x, y, h in saved["trajectory"]]
        self.observe_many([i for i, a in enumerate(self.agents) if a is not None])

    def start(self, i: int, ep: Episode) -> None:
        scene = self.dataset.scene(ep.scene_id)
        graph = scene.graph
        views = spectra = None
        if self.depth or self.rgb:
            key = (self.dataset.name, ep.scene_id, self.depth, self.rgb)
            views = self._views.get(key, lambda: self._view_table(ep.scene_id))
        if self.audio:
            key = (self.dataset.name, self._sound_source, ep.scene_id, ep.goal, ep.sound)
            spectra = self._spectra.get(
                key, lambda: self.audio_table(ep.scene_id, ep.goal, ep.sound)
            )
        agent = _Agent(
            episode=ep,
            neighbors=graph.neighbors,
            positions=graph.positions,
            hops_to_goal=graph.hops[ep.goal],
            node=ep.start,
            heading=ep.heading,
            distance=graph.geodesic(ep.start, ep.goal),
            views=views,
            spectra=spectra,
        )
        agent.trajectory.append(self._pose(agent))
        self.agents[i] = agent

    def _view_table(self, scene_id: str) -> NodeTable:
        n = self.dataset.scene(scene_id).graph.num_nodes
        table = NodeTable(
            n,
            view_shapes(self.depth, self.rgb),
            lambda nodes, headings: self.dataset.views_at(
                scene_id, nodes, headings, self.depth, self.rgb
            ),
        )
        stored = self.dataset.stored_views(scene_id, self.depth, self.rgb)
        if stored is not None:
            table.fill_all(stored)
        return table

    def audio_table(self, scene_id: str, goal: int, sound: str) -> SpectrogramTable:
        """The spectrograms of ``sound`` at ``goal`` heard from every (node, heading): read
        from disk where stored (spectrum_store.py), computed on first use elsewhere from the
        goal's RIR table, which every sound played at that goal shares (audio_tables.py)."""
        ds = self.dataset
        n = ds.scene(scene_id).graph.num_nodes
        if sound not in self._clips:
            self._clips[sound] = full_spectrum(
                ds.sounds.spectrum(sound, self._fft_size), self._fft_size
            )

        def compute_rirs(nodes: np.ndarray, headings: np.ndarray) -> np.ndarray:
            return ds.rirs_at(scene_id, goal, nodes, headings)

        def kept_rirs() -> NodeTable:
            return self._rirs.get((ds.name, scene_id, goal), lambda: self.goal_rirs(scene_id, goal))

        # With one sound per goal (heard) a goal's RIRs are never read again: none are kept.
        shared = self._rirs.budget > 0 and len(self.sound_names) > 1
        clip, shape = self._clips[sound], ds.spectrogram_shape
        args = (n, shape, clip, ds.fs, compute_rirs, kept_rirs if shared else None)
        source = (self._dataset_args, scene_id, goal, sound)
        if not spectrum_store.budget_bytes():
            return SpectrogramTable(*args, source=source)
        path = spectrum_store.table_path(ds.name, self._sound_source, scene_id, goal, sound)
        stored = spectrum_store.load(path, n, shape)

        def save(table: NodeTable) -> None:
            spectrum_store.save(path, table.ready, table.arrays["spectrogram"])

        if stored is not None:
            stored = (stored[0], {"spectrogram": stored[1]})
        return SpectrogramTable(*args, stored, save, source)

    def goal_rirs(self, scene_id: str, goal: int, save: bool = False) -> NodeTable:
        """The binaural RIRs from ``goal`` to every (node, heading): read from disk where
        ``avnav sim prewarm`` stored them, computed on first use elsewhere;
        ``save``: the table writes itself back (the prewarm's: a cold unheard run computes
        hundreds of RIRs a second, 353 KB each at 44.1 kHz, and writing them would soon fill
        the store's cap)."""
        ds = self.dataset
        n = ds.scene(scene_id).graph.num_nodes

        def compute(nodes: np.ndarray, headings: np.ndarray) -> np.ndarray:
            return ds.rirs_at(scene_id, goal, nodes, headings)

        if not spectrum_store.budget_bytes():
            return rir_table(n, ds.fs, compute, in_files=self._workers)
        path = spectrum_store.rir_table_path(ds.name, scene_id, goal)
        held = spectrum_store.load(path, n, (2, ds.fs))

        def write(table: NodeTable) -> None:
            spectrum_store.save(path, table.ready, table.arrays["rir"])

        return rir_table(n, ds.fs, compute, held, write if save else None, self._workers)

    # ---- stepping --------------------------------------------------------------------------

    @staticmethod
    def _pose(agent: _Agent) -> tuple[float, float, int]:
        x, y = agent.positions[agent.node]
        return (float(x), float(y), 90 * agent.heading % 360)

    def step_agent(self, i: int, action: int) -> tuple[float, bool, bool]:
        """Apply one action; returns (reward, terminated, truncated)."""
        agent = self.agents[i]
        agent.steps += 1
        success = False
        if action == STOP:
            success = agent.node == agent.episode.goal
            agent.success = success
        elif action == MOVE_FORWARD:
            nxt = int(agent.neighbors[agent.node, agent.heading])
            if nxt >= 0:
                agent.node = nxt
                agent.path_length += self.dataset.grid
            else:
                agent.collisions += 1
        elif action == TURN_LEFT:
            agent.heading = (agent.heading + 1) % 4
        elif action == TURN_RIGHT:
            agent.heading = (agent.heading - 1) % 4
        else:
            raise ValueError(f"action {action!r} is not one of 0 (STOP), 1, 2, 3")
        d_prev = agent.distance
        agent.distance = float(agent.hops_to_goal[agent.node]) * self.dataset.grid
        agent.trajectory.append(self._pose(agent))
        reward = SLACK_REWARD + (d_prev - agent.distance) + SUCCESS_REWARD * success
        terminated = action == STOP
        truncated = not terminated and agent.steps >= self.max_episode_steps
        return reward, terminated, truncated

    def shortest_path(self, i: int) -> list[tuple[float, float]]:
        """Positions (x, y) of a shortest path of agent ``i``'s episode, start to goal (the
        oracle's; found once per episode)."""
        agent = self.agents[i]
        if agent.best is None:
            ep = agent.episode
            nodes = self.dataset.scene(ep.scene_id).graph.shortest_path(
                ep.start, ep.heading, ep.goal
            )
            agent.best = [(float(x), float(y)) for x, y in agent.positions[nodes]]
        return agent.best

    def info(self, i: int) -> dict[str, Any]:
        """The episode's metrics so far (final once the episode has ended)."""
        agent = self.agents[i]
        ep = agent.episode
        success = agent.success
        return {
            "success": float(success),
            "spl": spl(success, ep.geodesic_distance, agent.path_length),
            "sna": sna(success, ep.num_action, agent.steps),
            "softspl": soft_spl(agent.distance, ep.geodesic_distance, agent.path_length),
            "distance_to_goal": agent.distance,
            "geodesic_distance": ep.geodesic_distance,
            "num_action": ep.num_action,
            "num_steps": agent.steps,
            "path_length": agent.path_length,
            "collisions": agent.collisions,
            "scene_id": ep.scene_id,
            "episode_id": ep.episode_id,
            "sound": ep.sound,
            "trajectory": list(agent.trajectory),
            "shortest_path": self.shortest_path(i),
            "goal_position": tuple(float(v) for v in agent.positions[ep.goal]),
        }

    def observe(self, i: int) -> None:
        """Write agent ``i``'s observation into row ``i`` of the buffers."""
        self.observe_many([i])

    def observe_many(self, rows) -> None:
        """Write the observations of several agents into their rows of the buffers, computing
        the views none of them has seen yet together (in parallel, observations.py)."""
        jobs = []
        for i in rows:
            agent = self.agents[i]
            for table in (agent.views, agent.spectra):
                if table is not None:
                    jobs.append((table, agent.node, agent.heading))
        if compute_missing(jobs):
            self._views.trim()
            self._spectra.trim()
            self._rirs.trim()
        for i in rows:
            agent = self.agents[i]
            for table in (agent.views, agent.spectra):
                if table is not None:
                    for k, a in table.arrays.items():
                        self.buffers[k][i] = a[agent.node, agent.heading]

    def observation(self, i: int) -> dict[str, np.ndarray]:
        return {k: v[i].copy() for k, v in self.buffers.items()}

    def observation_at(self, episode_id: str, x: float, y: float, heading_deg: float) -> dict:
        """What agent 0 of a fixed episode observes at a recorded pose (replaying a trajectory).

        The pose is snapped to the nearest graph node and heading; the same caches serve it.
        """
        self._place(episode_id, x, y, heading_deg)
        self.observe(0)
        return self.observation(0)

    def audio_at(self, episode_id: str, x: float, y: float, heading_deg: float) -> np.ndarray:
        """The binaural audio (2 ears (left first), fs samples) agent 0 of a fixed episode hears
        at a recorded pose: the episode's 1 s clip convolved with that pose's binaural RIR, as
        the spectrogram it observes is computed from (``dataset.fs`` samples per second)."""
        agent = self._place(episode_id, x, y, heading_deg)
        ep, ds = agent.episode, self.dataset
        rirs = ds.rirs_at(ep.scene_id, ep.goal, np.array([agent.node]), np.array([agent.heading]))
        clip = ds.sounds.spectrum(ep.sound, self._fft_size)
        return binaural_audio(clip, rirs, ds.fs)[0]

    def _place(self, episode_id: str, x: float, y: float, heading_deg: float) -> _Agent:
        """Agent 0 in a fixed episode at the graph node and heading nearest to a pose."""
        ep = self._episode_index.get(episode_id)
        if ep is None:
            raise KeyError(f"episode {episode_id!r} is not a fixed {self.split} episode")
        self.start(0, ep)
        agent = self.agents[0]
        agent.node = int(np.argmin(np.hypot(*(agent.positions - (x, y)).T)))
        agent.heading = int(round(heading_deg / 90.0)) % 4
        return agent


_ENV_DOC = """
    ## Description
    SoundSpaces' AudioGoal task on a procedural benchmark (or on real SoundSpaces data): the
    agent starts somewhere in an unseen house, a sound plays at the goal, and it must walk to the
    goal and call STOP there, seeing depth and/or RGB and hearing a binaural spectrogram.

    ## Action Space
    ``Discrete(4)``: 0 STOP, 1 MOVE_FORWARD (one grid step, 0.5 m replica-like / 1 m mp3d-like;
    blocked moves leave the agent in place and count a collision), 2 TURN_LEFT (+90 deg),
    3 TURN_RIGHT (-90 deg). Only integers are actions (Python or numpy ints, not floats, strings
    or booleans); a bad action, or a bad row of a batch, raises ``ValueError`` before any agent
    moves.

    ## Observation Space
    ``Dict`` with, depending on ``visual`` and ``audio``: ``depth`` ``Box(0, 1, (128, 128, 1),
    float32)`` (metres along the optical axis / 10, clipped at 10 m); ``rgb`` ``Box(0, 255,
    (128, 128, 3), uint8)``; ``spectrogram`` ``Box(0, inf, (65, 69, 2), float32)`` at 44.1 kHz
    (replica-like) or ``(65, 26, 2)`` at 16 kHz (mp3d-like, tiny): log1p of the 4x4-pooled STFT
    magnitude of 1 s of binaural audio, left ear first.

    ## Rewards
    ``-0.01 + (d_prev - d_now) + 10 * success`` with d the geodesic distance to the goal (m).

    ## Starting State
    A start node and heading and a goal node from the episode: sampled from the seed for the
    train split (geodesic > 4 m or 40 % of the scene's diameter, geodesic / euclidean > 1.1 for
    90 % of episodes), read in order from the fixed 500 val / 1000 test episodes otherwise; a
    seeded ``reset(seed=s)`` of the single env starts at fixed episode ``s`` (mod their number),
    so the copies of gymnasium's "sync"/"async" vector modes (seeded s, s+1, ...) start on
    different episodes (the vector entry point hands every episode out once, in order).
    ``reset(options={"episode_id": "17"})`` starts a given val/test episode, the vector env's
    ``options={"episode_ids": [...]}`` one per row; unknown option keys are an error.

    ## Episode End
    Terminated when the agent calls STOP (success if it stands on the goal node); truncated
    after ``max_episode_steps`` actions. Stepping the single env after its episode ended raises
    ``RuntimeError`` (call ``reset``); the vector env starts the row's next episode in the same
    step (gymnasium's same-step autoreset). Note: ``gym.make(..., max_episode_steps=N)`` is
    gymnasium's ``TimeLimit`` wrapper, not the env's own limit (which stays 500): a STOP on
    step N is then both terminated (by the env) and truncated (by the wrapper). ``info``
    carries ``success, spl, sna, softspl, distance_to_goal, geodesic_distance, num_action (n*),
    num_steps, path_length, collisions, scene_id, episode_id, sound, trajectory`` ((x, y,
    rotation in degrees) per step), ``shortest_path`` ((x, y) from start to goal),
    ``goal_position`` (x, y) and, on every step, the metrics as
    they would be if the episode ended there.

    ## Arguments
    ``dataset`` ("replica-like", "mp3d-like", "tiny" or "soundspaces:<root>[#replica|#mp3d]"),
    ``split`` ("train", "val", "test"), ``sounds`` ("heard": the telephone; "unheard": 73 / 11 /
    18 sound classes for train / val / test, drawn within families and balanced in spectrum and
    stationarity; "unheard-original": the first split, for comparison), ``visual`` ("depth",
    "rgb", "both", "none"), ``audio`` (bool), ``max_episode_steps`` (500), ``sound_folder`` (a
    folder of 1 s wav files replacing the procedural sounds), ``allow_pickle`` (SoundSpaces data
    only: read its Python pickles, which can run code, so only for files you trust),
    ``render_mode`` ("rgb_array": a top-down map).
"""


def _top_down(core: AudioGoalCore, i: int) -> np.ndarray:
    """Agent ``i``'s top-down map: walls, its path so far, the shortest path (green)."""
    agent = core.agents[i]
    scene = core.dataset.scene(agent.episode.scene_id)
    return top_down_map(scene, agent.trajectory, np.array(core.shortest_path(i)))


class AudioGoalEnv(gym.Env):
    __doc__ = "The AudioGoal task (``avnav/AudioGoal-v0``).\n" + _ENV_DOC
    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is not None or 'rgb_array'")
        self.render_mode = render_mode
        self.core = AudioGoalCore(num_agents=1, **kwargs)
        self.observation_space = self.core.single_observation_space
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._ended = False

    RESET_OPTIONS = ("episode", "episode_id")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = sorted(set(options) - set(self.RESET_OPTIONS))
        if unknown:
            raise ValueError(f"reset options {unknown} are unknown; known: {self.RESET_OPTIONS}")
        if seed is not None:
            # A seeded reset on val/test starts at fixed episode ``seed`` (mod their number):
            # gymnasium's sync/async vector envs seed copy i with seed + i, so each copy starts
            # on a different episode. Seed 0 starts at the first, as before.
            self.core.restart(start=seed)
        if "episode" in options:
            ep = options["episode"]
        elif "episode_id" in options:
            ep = self.core.episode(str(options["episode_id"]))
        else:
            ep = self.core.next_episode(self.np_random)
        self.core.start(0, ep)
        self.core.observe(0)
        self._ended = False
        return self.core.observation(0), self.core.info(0)

    def step(self, action):
        if self.core.agents[0] is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError(
                "the episode has ended (STOP or the step limit): call reset() before step()"
            )
        (a,) = check_actions(action, 1)
        reward, terminated, truncated = self.core.step_agent(0, int(a))
        self._ended = terminated or truncated
        self.core.observe(0)
        return self.core.observation(0), float(reward), terminated, truncated, self.core.info(0)

    def render(self):
        if self.render_mode != "rgb_array" or self.core.agents[0] is None:
            return None
        return _top_down(self.core, 0)


class AudioGoalVectorEnv(VectorEnv):
    __doc__ = (
        "``num_envs`` AudioGoal agents stepped together with numpy arrays (same-step autoreset).\n"
        "\n    When an episode ends, ``infos['final_info']`` holds its metrics and "
        "``infos['final_obs']`` its last observation, and the row starts the next episode.\n"
        "    ``copy=False`` returns the internal buffers (valid until the next step).\n" + _ENV_DOC
    )
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}
    RESET_OPTIONS = ("episode_ids",)

    def __init__(
        self, num_envs: int = 16, copy: bool = True, render_mode: str | None = None, **kwargs
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is not None or 'rgb_array'")
        self.render_mode = render_mode
        self.core = AudioGoalCore(num_agents=num_envs, **kwargs)
        self.num_envs = num_envs
        self.copy = copy
        self.single_observation_space = self.core.single_observation_space
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._rewards = np.zeros(num_envs, dtype=np.float64)
        self._terminations = np.zeros(num_envs, dtype=bool)
        self._truncations = np.zeros(num_envs, dtype=bool)

    def state(self) -> dict:
        """The batch's episodes, progress and episode generator, for an exact resume."""
        return {"core": self.core.state(), "np_random": self.np_random.bit_generator.state}

    def load_state(self, state: dict):
        """Continue from ``state()``; returns the observations, as ``reset`` does."""
        self.np_random.bit_generator.state = state["np_random"]
        self.core.load_state(state["core"])
        return self._obs(), {}

    def _obs(self):
        b = self.core.buffers
        return {k: v.copy() for k, v in b.items()} if self.copy else b

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """New episodes on every row; ``options={"episode_ids": [...]}`` (one val/test episode id
        per row) starts given episodes instead of the next ones in order."""
        options = options or {}
        unknown = sorted(set(options) - set(self.RESET_OPTIONS))
        if unknown:
            raise ValueError(f"reset options {unknown} are unknown; known: {self.RESET_OPTIONS}")
        ids = options.get("episode_ids")
        if ids is not None and len(ids) != self.num_envs:
            raise ValueError(f"episode_ids: {len(ids)} given for {self.num_envs} envs")
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
            self.core.restart()
        rng = self.np_random
        for i in range(self.num_envs):
            ep = self.core.episode(str(ids[i])) if ids is not None else self.core.next_episode(rng)
            self.core.start(i, ep)
        self.core.observe_many(range(self.num_envs))
        return self._obs(), {}

    def render(self):
        """With ``render_mode="rgb_array"``: a top-down map of every row's episode so far."""
        if self.render_mode != "rgb_array" or any(a is None for a in self.core.agents):
            return None
        return tuple(_top_down(self.core, i) for i in range(self.num_envs))

    def step(self, actions):
        if any(a is None for a in self.core.agents):
            raise RuntimeError("call reset() before step()")
        actions = check_actions(actions, self.num_envs)
        infos: dict[str, Any] = {}
        core, rng = self.core, self.np_random
        for i in range(self.num_envs):
            reward, term, trunc = core.step_agent(i, int(actions[i]))
            self._rewards[i], self._terminations[i], self._truncations[i] = reward, term, trunc
        # All agents move first, so their new views can be computed together.
        core.observe_many(range(self.num_envs))
        ended = np.flatnonzero(self._terminations | self._truncations).tolist()
        for i in ended:
            final = {"final_obs": core.observation(i), "final_info": core.info(i)}
            infos = self._add_info(infos, final, i)
            core.start(i, core.next_episode(rng))
        core.observe_many(ended)
        return (
            self._obs(),
            self._rewards.copy(),
            self._terminations.copy(),
            self._truncations.copy(),
            infos,
        )
