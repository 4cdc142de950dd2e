"""avnav/AudioGoal-v0 and its vector env: API, spaces, rewards, info, seeding, errors."""

from itertools import pairwise

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.io import wavfile

import trainer.sim  # noqa: F401  (registers the env)
from trainer.sim.agents import oracle_action
from trainer.sim.env import AudioGoalEnv, AudioGoalVectorEnv
from trainer.sim.navgraph import MOVE_FORWARD, STOP, TURN_LEFT

INFO_KEYS = {
    "success",
    "spl",
    "sna",
    "softspl",
    "distance_to_goal",
    "geodesic_distance",
    "num_action",
    "num_steps",
    "scene_id",
    "episode_id",
    "sound",
    "trajectory",
}


@pytest.mark.parametrize("dataset", ["replica-like", "mp3d-like", "tiny"])
@pytest.mark.parametrize("sounds", ["heard", "unheard"])
def test_check_env(dataset, sounds):
    env = gym.make("avnav/AudioGoal-v0", dataset=dataset, sounds=sounds, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize(
    "dataset,visual,spec_shape",
    [
        ("replica-like", "both", (65, 69, 2)),
        ("mp3d-like", "rgb", (65, 26, 2)),
        ("tiny", "none", (65, 26, 2)),
    ],
)
def test_observation_spaces(dataset, visual, spec_shape):
    env = AudioGoalEnv(dataset=dataset, split="val", visual=visual)
    obs, _ = env.reset(seed=0)
    assert env.observation_space["spectrogram"].shape == spec_shape
    assert obs["spectrogram"].shape == spec_shape and obs["spectrogram"].dtype == np.float32
    assert obs["spectrogram"].min() >= 0 and obs["spectrogram"].max() > 1e-3
    if visual in ("depth", "both"):
        assert (
            obs["depth"].shape == (128, 128, 1)
            and 0 <= obs["depth"].min() <= obs["depth"].max() <= 1
        )
    if visual in ("rgb", "both"):
        assert obs["rgb"].shape == (128, 128, 3) and obs["rgb"].dtype == np.uint8
    if visual == "none":
        assert set(obs) == {"spectrogram"}
    assert env.observation_space.contains(obs)
    assert env.action_space == gym.spaces.Discrete(4)


def test_rewards_and_final_info_follow_soundspaces():
    env = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False)
    _, info = env.reset(options={"episode_id": "3"})
    core, grid = env.core, env.core.dataset.grid
    d0 = info["geodesic_distance"]
    steps = 0
    while True:
        action = oracle_action(core, 0)
        before = core.agents[0].distance
        _, reward, terminated, truncated, info = env.step(action)
        steps += 1
        if action == MOVE_FORWARD:
            assert before - info["distance_to_goal"] == pytest.approx(grid)
            assert reward == pytest.approx(-0.01 + grid)
        elif action == STOP:
            assert reward == pytest.approx(-0.01 + 10.0)
            break
        else:
            assert reward == pytest.approx(-0.01)
        assert not terminated and not truncated
    assert terminated and not truncated
    assert INFO_KEYS <= set(info)
    assert info["success"] == 1.0 and info["spl"] == 1.0 and info["sna"] == 1.0
    assert info["num_steps"] == steps == info["num_action"]
    assert info["path_length"] == pytest.approx(d0)
    traj = info["trajectory"]
    assert len(traj) == steps + 1 and all(len(p) == 3 for p in traj)
    assert traj[-1][:2] == tuple(
        core.dataset.scene(info["scene_id"]).graph.positions[core.agents[0].episode.goal]
    )
    # The oracle walked the shortest path: the info's shortest path is the positions it visited.
    moved = [p[:2] for i, p in enumerate(traj) if i == 0 or p[:2] != traj[i - 1][:2]]
    assert info["shortest_path"] == moved
    assert sum(np.hypot(*np.subtract(b, a)) for a, b in pairwise(moved)) == pytest.approx(d0)


def test_collision_stop_elsewhere_and_moving_away():
    env = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False)
    env.reset(options={"episode_id": "0"})
    agent = env.core.agents[0]
    # Turn until facing a wall, then walk into it: the agent stays and a collision counts.
    for _ in range(4):
        if agent.neighbors[agent.node, agent.heading] < 0:
            break
        env.step(TURN_LEFT)
    else:
        while agent.neighbors[agent.node, agent.heading] >= 0:
            env.step(MOVE_FORWARD)
    node = agent.node
    _, reward, *_, info = env.step(MOVE_FORWARD)
    assert agent.node == node and info["collisions"] == 1 and reward == pytest.approx(-0.01)
    _, reward, terminated, _, info = env.step(STOP)
    assert terminated and info["success"] == 0.0 and info["spl"] == 0.0 and info["sna"] == 0.0
    assert reward == pytest.approx(-0.01)
    assert 0.0 <= info["softspl"] < 1.0


def test_same_seed_same_episodes_and_observations():
    def rollout(seed):
        env = AudioGoalEnv(dataset="tiny", split="train", sounds="unheard")
        obs, info = env.reset(seed=seed)
        frames, ids = [obs], [(info["scene_id"], info["sound"], info["trajectory"][0])]
        rng = np.random.default_rng(0)
        for _ in range(30):
            obs, _, term, trunc, info = env.step(int(rng.integers(4)))
            frames.append(obs)
            if term or trunc:
                obs, info = env.reset()
                ids.append((info["scene_id"], info["sound"], info["trajectory"][0]))
        return frames, ids

    a, ids_a = rollout(11)
    b, ids_b = rollout(11)
    assert ids_a == ids_b
    for fa, fb in zip(a, b, strict=True):
        assert all(np.array_equal(fa[k], fb[k]) for k in fa)
    starts = {rollout(s)[1][0] for s in (1, 2, 3, 4)}
    assert len(starts) > 1


def test_episode_limit_truncates_with_metrics():
    env = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False, max_episode_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(TURN_LEFT)
    assert truncated and not terminated and info["num_steps"] == 5 and info["success"] == 0.0
    wrapped = gym.make("avnav/AudioGoal-v0", dataset="tiny", split="val", max_episode_steps=3)
    wrapped.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = wrapped.step(TURN_LEFT)
    assert truncated and info["num_steps"] == 3 and "spl" in info


def test_vector_env_matches_single_env_and_autoresets():
    vec = AudioGoalVectorEnv(num_envs=3, dataset="tiny", split="val")
    single = AudioGoalEnv(dataset="tiny", split="val")
    obs, _ = vec.reset(seed=0)
    assert obs["depth"].shape == (3, 128, 128, 1) and obs["spectrogram"].shape == (3, 65, 26, 2)
    assert vec.observation_space.contains(obs)
    for i in range(3):  # rows take the fixed episodes in order
        o, info = single.reset(options={"episode_id": str(i)})
        assert info["episode_id"] == vec.core.agents[i].episode.episode_id
        assert np.array_equal(o["depth"], obs["depth"][i])
        assert np.array_equal(o["spectrogram"], obs["spectrogram"][i])
    ended = 0
    for _ in range(80):
        actions = np.array([oracle_action(vec.core, i) for i in range(3)])
        obs, rewards, term, trunc, infos = vec.step(actions)
        assert rewards.shape == (3,) and term.dtype == bool
        if term.any():
            assert infos["_final_info"].tolist() == term.tolist()
            assert (infos["final_info"]["success"][term] == 1.0).all()
            assert infos["final_obs"][np.flatnonzero(term)[0]]["depth"].shape == (128, 128, 1)
            ended += int(term.sum())
    assert ended >= 6
    made = gym.make_vec(
        "avnav/AudioGoal-v0", num_envs=2, vectorization_mode="vector_entry_point", dataset="tiny"
    )
    assert made.num_envs == 2 and made.single_action_space == gym.spaces.Discrete(4)


@pytest.mark.parametrize("visual", ["depth", "rgb"])
def test_views_computed_in_threads_equal_one_thread(monkeypatch, visual):
    # Missing views and spectrograms of a step are computed in parallel: the same actions must
    # give the same observations, rewards and episode ends with 1 or 3 threads.
    import trainer.sim.observations as observations

    def rollout(threads: str):
        monkeypatch.setenv("AVNAV_SIM_THREADS", threads)
        monkeypatch.setattr(observations, "_SHARED", {})  # cold caches for each rollout
        env = AudioGoalVectorEnv(num_envs=6, dataset="tiny", split="train", visual=visual)
        obs, _ = env.reset(seed=3)
        frames, ends = [{k: v.copy() for k, v in obs.items()}], []
        rng = np.random.default_rng(0)
        for _ in range(25):
            obs, rewards, term, trunc, infos = env.step(rng.integers(4, size=6))
            frames.append({k: v.copy() for k, v in obs.items()} | {"reward": rewards})
            if "final_obs" in infos:
                ends += [(i, infos["final_obs"][i]) for i in np.flatnonzero(infos["_final_obs"])]
        return frames, ends

    one, ends_one = rollout("1")
    three, ends_three = rollout("3")
    for a, b in zip(one, three, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    assert len(ends_one) == len(ends_three) > 0
    for (i, a), (j, b) in zip(ends_one, ends_three, strict=True):
        assert i == j and all(np.array_equal(a[k], b[k]) for k in a)


def test_bad_sim_threads_is_refused(monkeypatch):
    monkeypatch.setenv("AVNAV_SIM_THREADS", "two")
    with pytest.raises(ValueError, match="AVNAV_SIM_THREADS='two' must be a positive integer"):
        AudioGoalVectorEnv(num_envs=2, dataset="tiny", split="val")


def test_render_is_a_top_down_map():
    env = AudioGoalEnv(
        dataset="tiny", split="val", visual="none", audio=False, render_mode="rgb_array"
    )
    env.reset(seed=0)
    env.step(MOVE_FORWARD)
    img = env.render()
    assert (
        img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8 and max(img.shape[:2]) == 512
    )


@pytest.mark.parametrize(
    "kwargs,argument",
    [
        ({"dataset": "nope"}, "dataset"),
        ({"dataset": 3}, "dataset"),
        ({"split": "validation"}, "split"),
        ({"sounds": "loud"}, "sounds"),
        ({"visual": "lidar"}, "visual"),
        ({"audio": "yes"}, "audio"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"dataset": "soundspaces:/does/not/exist"}, "dataset"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        AudioGoalEnv(**{"dataset": "tiny", **kwargs})


def test_bad_sound_folders(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="sound_folder.*no .wav"):
        AudioGoalEnv(dataset="tiny", sound_folder=str(empty))
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "telephone.wav").write_bytes(b"not a wav file at all" * 20)
    with pytest.raises(ValueError, match="sound_folder: cannot read wav file .*telephone.wav"):
        AudioGoalEnv(dataset="tiny", sound_folder=str(broken))


def test_user_sound_folder_replaces_the_procedural_sounds(tmp_path):
    folder = tmp_path / "sounds"
    folder.mkdir()
    t = np.arange(22050) / 22050
    wavfile.write(
        folder / "telephone.wav", 22050, (0.3 * np.sin(2 * np.pi * 700 * t)).astype(np.float32)
    )
    env = AudioGoalEnv(dataset="tiny", split="val", sound_folder=str(folder), visual="none")
    own, info = env.reset(seed=0)
    base = AudioGoalEnv(dataset="tiny", split="val", visual="none")
    procedural, _ = base.reset(seed=0)
    assert info["sound"] == "telephone"
    assert not np.allclose(own["spectrogram"], procedural["spectrogram"])


def test_stepping_an_ended_episode_is_an_error_not_a_second_reward():
    env = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False)
    env.reset(options={"episode_id": "0"})
    terminated = False
    while not terminated:
        _, reward, terminated, truncated, info = env.step(oracle_action(env.core, 0))
    assert info["success"] == 1.0 and reward > 9
    with pytest.raises(RuntimeError, match="episode has ended.*reset"):
        env.step(STOP)  # SoundSpaces paid +9.99 again here
    env.reset()
    env.step(TURN_LEFT)  # a new episode steps again


@pytest.mark.parametrize("bad", [1.7, 0.2, "1", True, np.float32(1.0), 4, -1, [1, 2]])
def test_invalid_actions_change_nothing(bad):
    env = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False)
    env.reset(seed=0)
    before = env.core.state()
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    assert env.core.state() == before  # no step counted, nothing moved
    _, _, _, _, info = env.step(np.int64(MOVE_FORWARD))  # numpy integers are actions
    assert info["num_steps"] == 1


def test_a_bad_row_leaves_the_whole_batch_unmoved():
    vec = AudioGoalVectorEnv(num_envs=3, dataset="tiny", split="val", visual="none", audio=False)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step([1, 1, 1])  # before reset: a clear error, not an AttributeError
    vec.reset(seed=0)
    before = vec.core.state()
    for actions, match in (([1, 1, 7], r"action 7 \(row 2\)"), ([1.0, 1.0, 1.0], "integers"),
                           ([1, 1], "expected 3")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            vec.step(actions)
        assert vec.core.state() == before


def test_vector_reset_options_and_render_mode():
    vec = gym.make_vec(
        "avnav/AudioGoal-v0", num_envs=2, vectorization_mode="vector_entry_point",
        dataset="tiny", split="val", visual="none", render_mode="rgb_array",
    )  # fmt: skip
    vec.reset(options={"episode_ids": ["7", "3"]})
    assert [a.episode.episode_id for a in vec.unwrapped.core.agents] == ["7", "3"]
    frames = vec.render()
    assert len(frames) == 2 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    with pytest.raises(ValueError, match=r"reset options \['episode'\] are unknown"):
        vec.reset(options={"episode": "1"})
    with pytest.raises(ValueError, match="2 envs"):
        vec.reset(options={"episode_ids": ["1"]})
    single = AudioGoalEnv(dataset="tiny", split="val", visual="none", audio=False)
    with pytest.raises(ValueError, match=r"reset options \['episode_ids'\] are unknown"):
        single.reset(options={"episode_ids": ["1"]})


def test_sync_vector_copies_start_on_different_val_episodes():
    vec = gym.make_vec("avnav/AudioGoal-v0", num_envs=3, vectorization_mode="sync",
                       dataset="tiny", split="val", visual="none")  # fmt: skip
    _, infos = vec.reset(seed=0)
    assert list(infos["episode_id"]) == ["0", "1", "2"]
